"""Studies built on the engine: each a client of its one entry point (mtjsim.engine.execute.run: plan → result),
each on the study kit (:mod:`mtjsim.studies.kit`: claims, the claims matrix, the case runner, the report writer)
and registered in :mod:`mtjsim.studies.registry` (which makes its command).

- ``paper_example1``: the paper's Example 1 reproduced (``mtjsim paper example1``, the default job)
- ``paper_example2``: the paper's Example 2, the 14-DOF free-flyer (``mtjsim paper example2``)
- ``faults``: the fault matrix (``mtjsim faults``); ``demo``: the Fig. 4 cases side by side (``mtjsim demo``)
- ``analyze``: linearised error dynamics with python-control (``mtjsim analyze``); ``sweep_*``: ``mtjsim sweep``
"""
