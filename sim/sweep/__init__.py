"""``hydrarc-sweep``: the offline closed loop over many perturbed plants (Monte Carlo and grids).

* :mod:`.definition` -- the sweep YAML, the sweepable parameters, per-sample draws (pure);
* :mod:`.sample` -- one sample = one :func:`hydrarc.sim.runner.simulate` run, its row, the
  stable criterion (pure);
* :mod:`.table` -- the CSV/Parquet table, resumable;
* :mod:`.executors` -- in-process, local processes, Dask distributed;
* :mod:`.report` -- figures and the summary table; :mod:`.cli` -- the command.
"""
