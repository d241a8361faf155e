"""The engine: scenario → one immutable run plan → the in-process or the CAN engine → a run result.

- ``scenario``: keys, TOML/JSON/--set loading, validation (schema derived from the registries)
- ``plan``: a scenario made into a checked :class:`~mtjsim.engine.plan.RunPlan` and the parts it builds
- ``engine_inproc``: the in-process reference loop; ``engine_can``: the two nodes over CAN, supervised
- ``nodes``: one node of the CAN engine from a plan (also ``mtjsim plant`` / ``mtjsim controller``)
- ``execute``: the one entry point, ``run(plan, out) -> RunResult``
- ``results``: ticks.csv, summary.json, RunResult; ``report``: report.md and its plots
"""
