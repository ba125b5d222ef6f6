"""Who runs the samples: this process, local worker processes, or a Dask distributed cluster.

Every executor calls the same pure :func:`~hydrarc.sim.sweep.sample.run_sample` on the same
``(definition, key)`` and hands each finished row to a callback as soon as it is there (in
completion order; the table sorts). The row does not depend on the executor, the number of
workers or the completion order: it is seeded by the sample index.

* :func:`run_local` -- ``workers == 1``: in this process, in order; ``workers > 1``: a
  :class:`concurrent.futures.ProcessPoolExecutor` of that many processes (``spawn``: fresh
  interpreters, no state inherited from the caller).
* :func:`run_dask` -- a ``distributed.Client``: on the scheduler at ``address``
  (``tcp://HOST:PORT``, a cluster started with ``dask scheduler`` and ``dask worker``), or on a
  ``LocalCluster`` of ``n_workers`` processes started here. The definition is sent to the workers
  once (``scatter``); the workers need hydrarc installed, the same version.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import signal
import sys
import time
from typing import TextIO
from collections.abc import Callable, Sequence

from .definition import SweepDefinition
from .sample import SampleKey, run_sample

__all__ = ["Progress", "run_local", "run_dask", "DaskUnavailable", "SchedulerUnreachable"]

RowSink = Callable[[dict], None]


class DaskUnavailable(RuntimeError):
    """dask/distributed not installed."""


class SchedulerUnreachable(RuntimeError):
    """The Dask scheduler did not answer."""


class Progress:
    """A progress bar on ``stream`` (stderr): ``\\r``-updated on a terminal, a line per 10 %
    elsewhere (a log file)."""

    def __init__(self, total: int, stream: TextIO | None = None, enabled: bool = True, label: str = "samples") -> None:
        self.total, self.done, self.label = total, 0, label
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled and total > 0
        self.tty = self.enabled and hasattr(self.stream, "isatty") and self.stream.isatty()
        self.t0 = time.monotonic()
        self._next_line = 0.1
        self._last_draw = 0.0

    def update(self, n: int = 1) -> None:
        self.done += n
        if not self.enabled:
            return
        now = time.monotonic()
        if self.tty:
            if now - self._last_draw >= 0.2 or self.done == self.total:
                self._last_draw = now
                self.stream.write("\r" + self._line(now))
                if self.done == self.total:
                    self.stream.write("\n")
                self.stream.flush()
        elif self.done >= self._next_line * self.total or self.done == self.total:
            while self._next_line * self.total <= self.done:
                self._next_line += 0.1
            self.stream.write(self._line(now) + "\n")
            self.stream.flush()

    def _line(self, now: float) -> str:
        frac = self.done / self.total
        width = 30
        bar = "#" * int(frac * width) + "." * (width - int(frac * width))
        elapsed = now - self.t0
        rate = self.done / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else float("inf")
        eta_s = f"{eta:5.0f} s" if eta != float("inf") else "    ? s"
        return f"[{bar}] {self.done}/{self.total} {self.label}  {rate:6.2f}/s  ETA {eta_s}"


def _worker_ignores_interrupts() -> None:
    """Pool initializer: a Ctrl-C (SIGINT to the whole process group) is the parent's to handle;
    a worker finishes its sample and is then shut down by the parent."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_local(definition: SweepDefinition, keys: Sequence[SampleKey], sink: RowSink, workers: int,
              progress: Progress | None = None) -> None:
    """Run ``keys`` here (1 worker) or on ``workers`` local processes; ``sink(row)`` per row.

    An exception in the caller's thread (KeyboardInterrupt) cancels the samples not started and
    waits for the running ones (at most ``workers``) before it propagates: no orphan processes.
    """
    if workers <= 1:
        for k in keys:
            sink(run_sample(definition, k))
            if progress is not None:
                progress.update()
        return
    ctx = multiprocessing.get_context("spawn")
    pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_ignores_interrupts)
    try:
        futures = [pool.submit(run_sample, definition, k) for k in keys]
        for f in cf.as_completed(futures):
            sink(f.result())
            if progress is not None:
                progress.update()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _distributed():
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise DaskUnavailable("Dask is not installed (pip install 'hydrarc[sweep]': dask, distributed)") from None
    return distributed


def run_dask(definition: SweepDefinition, keys: Sequence[SampleKey], sink: RowSink, *, address: str | None = None,
             n_workers: int = 2, progress: Progress | None = None, connect_timeout_s: float = 10.0) -> None:
    """Run ``keys`` on a Dask cluster: the scheduler at ``address``, or a LocalCluster of
    ``n_workers`` single-threaded processes when ``address`` is None."""
    distributed = _distributed()
    cluster = None
    try:
        if address is None:
            cluster = distributed.LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                                               dashboard_address=None, host="127.0.0.1")
            client = distributed.Client(cluster)
        else:
            try:
                client = distributed.Client(address, timeout=connect_timeout_s)
            except (OSError, TimeoutError) as exc:
                raise SchedulerUnreachable(f"--scheduler {address}: no Dask scheduler answered "
                                           f"({type(exc).__name__}: {exc})") from None
        with client:
            run_on_client(client, definition, keys, sink, progress)
    finally:
        if cluster is not None:
            cluster.close()


def run_on_client(client, definition: SweepDefinition, keys: Sequence[SampleKey], sink: RowSink,
                  progress: Progress | None = None) -> None:
    """Run ``keys`` through an open ``distributed.Client`` (the tests bring their own cluster)."""
    distributed = _distributed()
    if not keys:
        return
    [d] = client.scatter([definition], broadcast=True)
    names = [f"hydrarc-sample-{k.scenario}-{k.controller}-{k.sample}-{definition.fingerprint()}" for k in keys]
    futures = client.map(run_sample, [d] * len(keys), list(keys), key=names, pure=False)
    try:
        for f in distributed.as_completed(futures):
            sink(f.result())
            f.release()
            if progress is not None:
                progress.update()
    except BaseException:
        client.cancel(futures)
        raise
