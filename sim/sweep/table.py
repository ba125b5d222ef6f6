"""The sweep's table: one row per sample, CSV (always) and Parquet (with pyarrow), resumable.

Files in the output folder:

* ``samples.csv`` -- the table, sorted by (scenario, controller, sample) once a run completes;
  while it runs, each finished row is appended at once (so an interrupted run keeps what it
  computed). Floats are written with ``repr`` (the shortest text that reads back to the same
  double): the file is a bit-exact record, two runs of the same samples give the same bytes.
* ``samples.parquet`` -- the same sorted table (written at the end of a run; needs pyarrow).
* ``sweep.json`` -- the definition's fingerprint and the columns: a rerun into the folder
  resumes (skips the rows already present) only under the same fingerprint.

A truncated last line (a run killed while writing) is dropped on reading.
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any, TextIO

from .sample import SampleKey

__all__ = ["TableError", "SweepTable", "read_csv", "write_parquet", "format_value", "parse_value"]

CSV_NAME = "samples.csv"
PARQUET_NAME = "samples.parquet"
META_NAME = "sweep.json"


class TableError(ValueError):
    """An output folder that cannot be used (one line)."""


def format_value(value, tp: type) -> str:
    if tp is float:
        return repr(float(value))
    if tp is bool:
        return "true" if value else "false"
    if tp is int:
        return str(int(value))
    return str(value)


def parse_value(text: str, tp: type):
    if tp is float:
        return float(text)
    if tp is bool:
        if text not in ("true", "false"):
            raise ValueError(f"not a boolean: {text!r}")
        return text == "true"
    if tp is int:
        return int(text)
    return text


def read_csv(path: str | Path, columns: tuple[tuple[str, type], ...] | None = None) -> tuple[list[str], list[dict]]:
    """Read a sweep CSV: (column names, rows as dicts of typed values).

    ``columns`` (name, type) gives the types; without it they are inferred from the names
    (key and metric columns known, parameters float unless they hold text). Malformed lines
    (a truncated last one) are skipped.
    """
    from .definition import PARAMETERS
    from .sample import CONDITION_COLUMNS, KEY_COLUMNS, METRIC_COLUMNS

    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        try:
            header = next(reader)
        except StopIteration:
            return [], []
        if columns is not None:
            types = dict(columns)
        else:
            types = dict(KEY_COLUMNS) | dict(METRIC_COLUMNS) | dict(CONDITION_COLUMNS)
            for n in header:
                if n not in types:
                    types[n] = str if n in PARAMETERS and PARAMETERS[n].categorical else float
        rows = []
        for fields in reader:
            if len(fields) != len(header):
                continue
            try:
                rows.append({n: parse_value(v, types.get(n, str)) for n, v in zip(header, fields, strict=True)})
            except ValueError:
                continue
    return header, rows


def write_parquet(path: str | Path, columns: tuple[tuple[str, type], ...], rows: list[dict]) -> None:
    """Write ``rows`` as Parquet with a fixed schema (string, int64, float64, bool)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    pa_type = {str: pa.string(), int: pa.int64(), float: pa.float64(), bool: pa.bool_()}
    schema = pa.schema([(n, pa_type[t]) for n, t in columns])
    arrays = [pa.array([r[n] for r in rows], type=pa_type[t]) for n, t in columns]
    table = pa.Table.from_arrays(arrays, schema=schema)
    tmp = Path(str(path) + ".tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)


def _key(row: dict) -> SampleKey:
    return SampleKey(row["scenario"], row["controller"], int(row["sample"]))


class SweepTable:
    """The rows of one output folder: open (resume), append, finish (sort, Parquet)."""

    def __init__(self, folder: str | Path, columns: tuple[tuple[str, type], ...], fingerprint: str) -> None:
        self.folder = Path(folder)
        self.columns = columns
        self.names = [n for n, _t in columns]
        self.fingerprint = fingerprint
        self.rows: dict[SampleKey, dict] = {}
        self._file: TextIO | None = None
        self._writer: Any = None  # csv writer on _file
        self._new_files: list[Path] = []
        self._new_folder = False

    @property
    def csv_path(self) -> Path:
        return self.folder / CSV_NAME

    @property
    def parquet_path(self) -> Path:
        return self.folder / PARQUET_NAME

    def open(self) -> int:
        """Create the folder or resume from it; returns the number of rows already there.

        Raises :class:`TableError` when the folder holds a sweep of another definition.
        """
        self._new_folder = not self.folder.exists()
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise TableError(f"{self.folder}: cannot create the output folder: {exc.strerror or exc}") from None
        meta_path = self.folder / META_NAME
        self._new_files = [p for p in (meta_path, self.csv_path) if not p.exists()]
        if meta_path.exists():
            try:
                meta = json.loads(meta_path.read_text(encoding="utf-8"))
            except (OSError, ValueError) as exc:
                raise TableError(f"{meta_path}: unreadable ({exc}); use another --out") from None
            if meta.get("fingerprint") != self.fingerprint or meta.get("columns") != self.names:
                raise TableError(f"{self.folder}: holds a sweep of another definition (seed, base, parameters, "
                                 "plant, sensors, duration or stability differ); use another --out")
        elif self.csv_path.exists():
            raise TableError(f"{self.folder}: has a {CSV_NAME} but no {META_NAME}; use another --out")
        if self.csv_path.exists():
            header, rows = read_csv(self.csv_path, self.columns)
            if header and header != self.names:
                raise TableError(f"{self.csv_path}: its columns are not this sweep's; use another --out")
            for r in rows:
                self.rows.setdefault(_key(r), r)
        try:
            meta_path.write_text(json.dumps({"fingerprint": self.fingerprint, "columns": self.names}, indent=1)
                                 + "\n", encoding="utf-8")
            self._rewrite_csv()  # clean (drops a truncated line) before appending to it
            # kept open across add() calls, closed by finish()/close()
            self._file = open(self.csv_path, "a", newline="", encoding="utf-8")  # noqa: SIM115
        except OSError as exc:
            raise TableError(f"{self.folder}: cannot write: {exc.strerror or exc}") from None
        self._writer = csv.writer(self._file, lineterminator="\n")
        return len(self.rows)

    def missing(self, keys: Iterable[SampleKey]) -> list[SampleKey]:
        """The keys not yet in the table, in order."""
        return [k for k in keys if k not in self.rows]

    def add(self, row: dict) -> None:
        """Record one finished row (appended to the CSV at once)."""
        key = _key(row)
        if key in self.rows:
            return
        self.rows[key] = row
        assert self._writer is not None and self._file is not None
        self._writer.writerow([format_value(row[n], t) for n, t in self.columns])
        self._file.flush()

    def sorted_rows(self) -> list[dict]:
        return [self.rows[k] for k in sorted(self.rows)]

    def _rewrite_csv(self) -> None:
        tmp = self.folder / (CSV_NAME + ".tmp")
        with open(tmp, "w", newline="", encoding="utf-8") as f:
            w = csv.writer(f, lineterminator="\n")
            w.writerow(self.names)
            for r in self.sorted_rows():
                w.writerow([format_value(r[n], t) for n, t in self.columns])
        os.replace(tmp, self.csv_path)

    def finish(self, parquet: bool = True) -> None:
        """Close, rewrite the CSV sorted, write the Parquet file."""
        if self._file is not None:
            self._file.close()
            self._file = None
        self._rewrite_csv()
        if parquet:
            write_parquet(self.parquet_path, self.columns, self.sorted_rows())

    def close(self) -> None:
        """Close without finishing (an interrupted run: the appended rows stay for a resume)."""
        if self._file is not None:
            self._file.close()
            self._file = None

    def discard_if_empty(self) -> None:
        """Close; if no row was ever written, remove what :meth:`open` created (a run that could
        not start leaves nothing behind)."""
        self.close()
        if self.rows:
            return
        for p in self._new_files:
            p.unlink(missing_ok=True)
        if self._new_folder:
            with contextlib.suppress(OSError):  # not empty after all: leave it
                self.folder.rmdir()

