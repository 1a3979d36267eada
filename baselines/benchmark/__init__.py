"""The benchmark, in layers: jobs -> runner -> aggregate -> figures.

- :mod:`~baselines.benchmark.jobs`: scenarios, controllers, picklable jobs, one job ->
  one row, and the plan of a run (:func:`~baselines.benchmark.jobs.plan_jobs`);
- :mod:`~baselines.benchmark.runner`: a run into a resumable ``results.jsonl``, on a
  backend of :mod:`baselines.common.backends` (serial, processes, Ray);
- :mod:`~baselines.benchmark.aggregate`: cost ratios, the tables, ``summary.md``;
- :mod:`~baselines.benchmark.figures`: ``tracking.png``, ``estimates.png``,
  ``cost_ratio.png`` (matplotlib, the ``plot`` extra);
- :mod:`~baselines.benchmark.reliability`: the measurements of
  ``scripts/reliability.py`` (the speed harness is ``benchmarks/speed.py``, not
  installed).

Importing this package imports none of them.
"""
