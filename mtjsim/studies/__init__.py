"""Studies built on the engine: each a client of its one entry point (mtjsim.engine.execute.run: plan → result).

- ``paper_example1``: the paper's Example 1 reproduced (``mtjsim paper example1``, the default job)
- ``analyze``: linearised error dynamics with python-control (``mtjsim analyze``)
- ``demo``: the Fig. 4 cases side by side (``mtjsim demo``)
"""
