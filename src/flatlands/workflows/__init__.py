"""Orchestration: the only layer that combines building, the front end, evaluation and the
report (docs/architecture.md).

- :mod:`~flatlands.workflows.benchmark`: every method, sweeps and studies, then the report;
- :mod:`~flatlands.workflows.end_to_end`: rendered scenes through the front end and methods;
- :mod:`~flatlands.workflows.sweep`: one evaluation per guidance scale or step count;
- :mod:`~flatlands.workflows.multi_solution`: the multi-solution study's runner;
- :mod:`~flatlands.workflows.complete`: camera frames to completions (``flatlands complete``);
- :mod:`~flatlands.workflows.ensemble`: training the LaMa-Ensemble members.
"""
