"""``hydrarc-sweep``: Monte Carlo / grid sweeps of the offline closed loop over the plant's
uncertainty, and their report.

::

    hydrarc-sweep SWEEP.yaml [--samples N] [--out DIR] [--workers N | --scheduler ADDR | --dask-cluster N]
                             [--map A,B] [--no-report] [--quiet]
    hydrarc-sweep report DIR|TABLE.csv [--out DIR] [--map A,B]

The first form runs every (scenario, controller, sample) row the definition asks for that is not
yet in ``DIR/samples.csv`` (default ``DIR``: ``runs/<definition's name>``), writes the table
(CSV, Parquet) and the report (``DIR/report``), and prints the summary table. Executors: local
processes (default: ``--workers`` = every core of this machine; 1 = in this process), the Dask
scheduler at ``--scheduler tcp://HOST:PORT`` (started with ``dask scheduler`` and ``dask worker
tcp://HOST:PORT --nthreads 1 --nworkers N`` on each machine, hydrarc installed there), or
``--dask-cluster N``: a Dask LocalCluster of N processes. The table is the same whichever runs
it. A progress bar goes to stderr (``--quiet``: none).

A bad definition or command line: one line on stderr, exit status 2, nothing run. A scheduler
that does not answer: exit status 1. Ctrl-C or SIGTERM: the samples not started are cancelled, the
running ones finish, the rows so far stay (exit status 130); a rerun resumes.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import sys
from pathlib import Path
from typing import NoReturn
from collections.abc import Sequence

from hydrarc.cli import CommandLineError, OneLineArgumentParser
from hydrarc.config import ConfigError

from .definition import PARAMETERS, load_definition
from .executors import DaskUnavailable, Progress, SchedulerUnreachable, run_dask, run_local
from .sample import columns_for, sample_keys
from .table import CSV_NAME, SweepTable, TableError, read_csv

__all__ = ["main", "build_run_parser", "build_report_parser"]

_PROG = "hydrarc-sweep"
_ADDRESS = re.compile(r"^((tcp|tls|inproc|ucx|ws|wss)://)?[A-Za-z0-9_.\-\[\]:]+:\d+$")


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}")
    return v


def build_run_parser() -> argparse.ArgumentParser:
    p = OneLineArgumentParser(prog=_PROG, description="Sweep the offline closed loop over the plant's uncertainty.")
    p.add_argument("definition", metavar="SWEEP.yaml", help="sweep definition (config/sweep.yaml is the example)")
    p.add_argument("--samples", type=_positive_int, default=None, metavar="N",
                   help="samples per scenario and controller (default: the definition's)")
    p.add_argument("--out", default=None, metavar="DIR", help="output folder (default runs/<name of SWEEP.yaml>)")
    ex = p.add_mutually_exclusive_group()
    ex.add_argument("--workers", type=_positive_int, default=None, metavar="N",
                    help=f"local worker processes (default: all {_cores()} cores; 1: in this process)")
    ex.add_argument("--scheduler", default=None, metavar="ADDR", help="Dask scheduler address, tcp://HOST:PORT")
    ex.add_argument("--dask-cluster", type=_positive_int, default=None, metavar="N",
                    help="run on a Dask LocalCluster of N worker processes started here")
    p.add_argument("--map", default=None, metavar="A,B", help="the stability map's two parameters")
    p.add_argument("--no-report", action="store_true", help="write the table only")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def build_report_parser() -> argparse.ArgumentParser:
    p = OneLineArgumentParser(prog=f"{_PROG} report", description="Figures and summary of a sweep table.")
    p.add_argument("table", metavar="DIR|TABLE.csv", help="a sweep's output folder or its samples.csv")
    p.add_argument("--out", default=None, metavar="DIR", help="where to write (default: the table's folder/report)")
    p.add_argument("--map", default=None, metavar="A,B", help="the stability map's two parameters")
    return p


def _terminate(signum, frame) -> None:  # noqa: ARG001 - signal handler signature
    raise KeyboardInterrupt


def _fail(message: str, status: int = 2) -> NoReturn:
    sys.stderr.write(f"{_PROG}: {message}\n")
    raise SystemExit(status)


def _parse_map(text: str | None) -> tuple[str, str] | None:
    if text is None:
        return None
    parts = text.split(",")
    if len(parts) != 2 or parts[0] == parts[1]:
        _fail(f"--map: expected two different parameter names A,B, got {text!r}")
    for name in parts:
        if name not in PARAMETERS or PARAMETERS[name].categorical:
            _fail(f"--map: {name!r} is not a numeric sweep parameter (known: "
                  f"{', '.join(n for n, p in PARAMETERS.items() if not p.categorical)})")
    return parts[0], parts[1]


def _report(rows: list[dict], out: Path, pair: tuple[str, str] | None) -> None:
    from .report import summarize_table, summary_markdown, write_report

    try:
        paths = write_report(rows, out, stability_map=pair)
    except ValueError as exc:
        _fail(str(exc))
    except RuntimeError as exc:  # no matplotlib
        _fail(str(exc), 1)
    except OSError as exc:
        _fail(f"{out}: cannot write the report: {exc.strerror or exc}", 1)
    sys.stdout.write(summary_markdown(summarize_table(rows)))
    sys.stderr.write(f"{_PROG}: report: {len(paths)} files in {out}\n")


def _main_report(argv: Sequence[str]) -> int:
    try:
        args = build_report_parser().parse_args(argv)
    except CommandLineError as exc:
        _fail(f"report: {exc}")
    src = Path(args.table)
    csv_path = src / CSV_NAME if src.is_dir() else src
    if not csv_path.is_file():
        _fail(f"report: {csv_path}: no sweep table there")
    pair = _parse_map(args.map)
    try:
        header, rows = read_csv(csv_path)
    except (OSError, UnicodeDecodeError) as exc:
        _fail(f"report: {csv_path}: cannot read: {exc}")
    needed = {"scenario", "controller", "sample", "stable", "unstable_reason", "max_abs_error_m", "rms_error_m"}
    if not needed <= set(header):
        _fail(f"report: {csv_path}: not a sweep table (columns {', '.join(sorted(needed - set(header)))} missing)")
    out = Path(args.out) if args.out else csv_path.parent / "report"
    _report(rows, out, pair)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "report":
        return _main_report(argv[1:])
    try:
        args = build_run_parser().parse_args(argv)
    except CommandLineError as exc:
        _fail(str(exc))
    if args.scheduler is not None and not _ADDRESS.match(args.scheduler):
        _fail(f"--scheduler: expected an address like tcp://HOST:PORT, got {args.scheduler!r}")
    pair = _parse_map(args.map)
    try:
        definition = load_definition(args.definition)
    except ConfigError as exc:
        _fail(str(exc))
    if args.samples is not None:
        definition = definition.with_samples(args.samples)
    swept = [n for n, d in definition.parameters if not PARAMETERS[n].categorical and d.kind != "value"]
    if pair is not None:
        for name in pair:
            if name not in swept:
                _fail(f"--map: {name} is not swept by {args.definition} (swept: {', '.join(swept) or 'none'})")
    dask = args.scheduler is not None or args.dask_cluster is not None
    if dask:
        try:
            import distributed  # noqa: F401
        except ImportError:
            _fail("--scheduler/--dask-cluster: Dask is not installed (pip install 'hydrarc[sweep]')")
    try:
        import pyarrow  # noqa: F401
        parquet = True
    except ImportError:
        parquet = False
        sys.stderr.write(f"{_PROG}: pyarrow is not installed: CSV only, no Parquet (pip install 'hydrarc[sweep]')\n")
    out = Path(args.out) if args.out else Path("runs") / Path(args.definition).stem
    table = SweepTable(out, columns_for(definition), definition.fingerprint())
    try:
        already = table.open()
    except TableError as exc:
        _fail(str(exc))
    keys = table.missing(sample_keys(definition))
    workers = args.workers if args.workers is not None else _cores()
    where = (f"Dask scheduler {args.scheduler}" if args.scheduler else
             f"a Dask LocalCluster of {args.dask_cluster} workers" if args.dask_cluster else
             "this process" if workers == 1 else f"{workers} local worker processes")
    total = len(definition.scenarios) * len(definition.controllers) * definition.samples
    ns, nc = len(definition.scenarios), len(definition.controllers)
    sys.stderr.write(f"{_PROG}: {total} samples ({ns} scenario{'s' if ns > 1 else ''} x {nc} controller"
                     f"{'s' if nc > 1 else ''} x {definition.samples}); {already} rows already in "
                     f"{table.csv_path}; running {len(keys)} on {where}\n")
    progress = Progress(len(keys), enabled=not args.quiet)
    previous_term = signal.signal(signal.SIGTERM, _terminate)  # SIGTERM as Ctrl-C: keep the rows, stop the workers
    try:
        if args.scheduler is not None:
            run_dask(definition, keys, table.add, address=args.scheduler, progress=progress)
        elif args.dask_cluster is not None:
            run_dask(definition, keys, table.add, n_workers=args.dask_cluster, progress=progress)
        else:
            run_local(definition, keys, table.add, workers, progress=progress)
    except KeyboardInterrupt:
        table.close()
        sys.stderr.write(f"\n{_PROG}: interrupted; {len(table.rows)} rows kept in {table.csv_path}, "
                         "a rerun resumes\n")
        return 130
    except (SchedulerUnreachable, DaskUnavailable) as exc:
        table.discard_if_empty()  # nothing ran: leave no half-started output folder
        _fail(str(exc), 1)
    except Exception as exc:  # a bug in a sample: say which, keep the rows
        table.close()
        _fail(f"a sample failed: {type(exc).__name__}: {exc}; {len(table.rows)} rows kept in {table.csv_path}", 1)
    finally:
        signal.signal(signal.SIGTERM, previous_term)
    table.finish(parquet=parquet)
    sys.stderr.write(f"{_PROG}: table: {table.csv_path}" + (f", {table.parquet_path}" if parquet else "") + "\n")
    if not args.no_report:
        _report(table.sorted_rows(), out / "report", pair)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
