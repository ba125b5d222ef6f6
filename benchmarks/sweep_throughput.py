"""hydrarc-sweep throughput: samples/s with 1 and 2 local workers and a Dask LocalCluster, the
per-sample cost, and how the wall time scales with the number of samples (prints figures).

::

    .venv/bin/python benchmarks/sweep_throughput.py [--definition config/sweep.yaml]
        [--scenario fast-sine] [--controller arcd] [--samples 12,24,48] [--dask-workers 2] [--cost-samples 8]

Every executor runs the same rows (the definition's first samples of one scenario and
controller, the study's uncertainty box by default) through the real code path
(:func:`hydrarc.sim.sweep.executors.run_local` / ``run_dask``), pool or cluster start-up
included: that is what a user waits for. A least-squares line ``t = t0 + n c`` over the sample
counts separates the start-up ``t0`` from the cost per sample ``c``. Then the in-process cost
of one sample for each scenario and controller of the definition (``--cost-samples`` each).
The rows of every executor are checked to be identical (a benchmark must not measure a wrong
result fast). Wall-clock figures on a shared machine: keep other heavy jobs off.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import time
from pathlib import Path

import numpy as np

from hydrarc.sim.sweep.definition import load_definition
from hydrarc.sim.sweep.executors import run_dask, run_local
from hydrarc.sim.sweep.sample import SampleKey, run_sample

REPO = Path(__file__).resolve().parents[1]


def _cpu_s() -> float:
    """CPU seconds of this process and of its finished children (pool and cluster workers are
    joined when the run ends)."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _timed(fn) -> tuple[float, float, list[dict]]:
    """(wall s, CPU s, rows sorted)."""
    rows: list[dict] = []
    c0 = _cpu_s()
    t0 = time.perf_counter()
    fn(rows.append)
    wall = time.perf_counter() - t0
    return wall, _cpu_s() - c0, sorted(rows, key=lambda r: (r["scenario"], r["controller"], r["sample"]))


def _same(a: list[dict], b: list[dict]) -> bool:
    if len(a) != len(b):
        return False
    for ra, rb in zip(a, b, strict=True):
        for k in ra:
            va, vb = ra[k], rb[k]
            if isinstance(va, float) and va != va and vb != vb:
                continue
            if va != vb:
                return False
    return True


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--definition", default=str(REPO / "config" / "sweep.yaml"))
    ap.add_argument("--scenario", default="fast-sine")
    ap.add_argument("--controller", default="arcd")
    ap.add_argument("--samples", default="12,24,48", help="sample counts for the scaling line")
    ap.add_argument("--dask-workers", type=int, default=2)
    ap.add_argument("--cost-samples", type=int, default=8, help="in-process samples per scenario and controller")
    args = ap.parse_args(argv)
    d = load_definition(args.definition)
    counts = [int(v) for v in args.samples.split(",")]
    print(f"definition {args.definition}: parameters {', '.join(n for n, _ in d.parameters)}; "
          f"rows {args.scenario}/{args.controller}, samples {counts}")
    executors = {
        "local, 1 worker (in process)": lambda keys, sink: run_local(d, keys, sink, 1),
        "local, 2 workers": lambda keys, sink: run_local(d, keys, sink, 2),
        f"Dask LocalCluster, {args.dask_workers} workers": lambda keys, sink: run_dask(
            d, keys, sink, n_workers=args.dask_workers),
    }
    reference: dict[int, list[dict]] = {}
    print()
    load = " ".join(f"{v:.2f}" for v in os.getloadavg())
    print(f"load average before: {load} (2 cores: other jobs slow every figure)")
    print("| executor | " + " | ".join(f"{n} samples: s (samples/s)" for n in counts)
          + " | start-up t0 s | per sample c s | samples/s at large n | CPU s per sample |")
    print("|---|" + "---|" * len(counts) + "---|---|---|---|")
    for name, run in executors.items():
        times = []
        cells = []
        cpu = 0.0
        for n in counts:
            keys = [SampleKey(args.scenario, args.controller, k) for k in range(n)]
            t, c_s, rows = _timed(lambda sink, run=run, keys=keys: run(keys, sink))
            cpu += c_s
            if n not in reference:
                reference[n] = rows
            elif not _same(rows, reference[n]):
                raise SystemExit(f"{name}: rows differ from the first executor's for {n} samples")
            times.append(t)
            cells.append(f"{t:.2f} ({n / t:.2f})")
        if len(counts) > 1:
            c, t0 = np.polyfit(np.array(counts, dtype=float), np.array(times), 1)
        else:
            c, t0 = times[0] / counts[0], 0.0
        print(f"| {name} | " + " | ".join(cells) + f" | {t0:.2f} | {c:.3f} | {1.0 / c:.2f} | {cpu / sum(counts):.3f} |",
              flush=True)
    print("\n(rows identical across the executors: checked)")
    print()
    print("in-process cost of one sample (median, min-max over the first samples of the definition):")
    print("| scenario | controller | median s | min s | max s | CPU s (median) |")
    print("|---|---|---|---|---|---|")
    for sc in d.scenarios:
        for ctrl in d.controllers:
            costs, cpus = [], []
            for k in range(args.cost_samples):
                c0 = time.process_time()
                t0 = time.perf_counter()
                run_sample(d, SampleKey(sc, ctrl, k))
                costs.append(time.perf_counter() - t0)
                cpus.append(time.process_time() - c0)
            print(f"| {sc} | {ctrl} | {statistics.median(costs):.3f} | {min(costs):.3f} | {max(costs):.3f} "
                  f"| {statistics.median(cpus):.3f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
