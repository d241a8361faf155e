"""The engine: scenario → one immutable run plan → the in-process or the CAN engine → a run result.

- ``scenario``: keys, TOML/JSON/--set loading, validation (schema derived from the registries, as registered now)
- ``plan``: a scenario made into a checked :class:`~mtjsim.engine.plan.RunPlan`, its parts built once
- ``engine_inproc``: the in-process reference loop; ``engine_can``: the two nodes over CAN, supervised
- ``node``: a node's own entry point (``node_main``, ``python -m mtjsim.engine.node``); ``nodes``: one node's
  link and run from a plan; ``fork``: a node forked from the runner
- ``execute``: the one entry point, ``run(plan, out) -> RunResult``
- ``results``: ticks.csv, summary.json, RunResult; ``report``: report.md, its plots, Markdown and HTML
- ``outdir``: a run's folder, staged; ``progress``: one progress display for every long job; ``errors``:
  the error kinds and how a command reports them
"""
