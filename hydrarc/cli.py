"""Command-line plumbing shared by every hydrarc program.

A bad command line is one line on stderr naming the problem and exit status 2, like a bad
config: :class:`OneLineArgumentParser` raises :class:`CommandLineError` instead of printing
argparse's usage block and exiting, so each program reports it with its own prefix.
"""

from __future__ import annotations

import argparse

__all__ = ["CommandLineError", "OneLineArgumentParser"]


class CommandLineError(ValueError):
    """A bad command line, worded as one line."""


class OneLineArgumentParser(argparse.ArgumentParser):
    """argparse whose errors raise :class:`CommandLineError` (no usage block, no exit)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise CommandLineError(message)
