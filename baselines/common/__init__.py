"""What the benchmark and the RL layer both use.

- :mod:`~baselines.common.scenarios`: the scenarios, name -> env;
- :mod:`~baselines.common.backends`: where jobs run (serial, processes, Ray);
- :mod:`~baselines.common.intervals`: the IQM and its stratified-bootstrap intervals.

Importing this package imports none of them.
"""
