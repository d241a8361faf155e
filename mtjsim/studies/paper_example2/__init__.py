"""``mtjsim paper example2``: the paper's Example 2, the 14-DOF free-flyer capturing a drifting object.

- :mod:`.cases` — TJ, MB and MTJ (Table III), the readings, the actuator groups
- :mod:`.metrics` — what a run shows (a pure function of its ticks)
- :mod:`.claims` — the claims judged on each reading's metrics, why they do not hold, what shapes a reading
- :mod:`.evidence` — the linear analysis at the manoeuvre's start, what the plan needs of each actuator
- :mod:`.figures`, :mod:`.report` — Figs. 6 and 7, k; example2.md / .html / .json
- :mod:`.study` — the study: :func:`reproduce`, and ``main`` for the command line
"""

from mtjsim.studies.paper_example2.cases import CASES, LABELS
from mtjsim.studies.paper_example2.claims import claims
from mtjsim.studies.paper_example2.metrics import metrics
from mtjsim.studies.paper_example2.study import Options, reproduce

__all__ = ["CASES", "LABELS", "Options", "claims", "metrics", "reproduce"]
