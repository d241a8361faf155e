"""``mtjsim paper example1``: the paper's Example 1 reproduced through the real co-simulation path.

- :mod:`.cases` — the cases (``--set`` overrides of ``example1.toml``), their names, the claim → cases map
- :mod:`.claims` — the claims judged on one reading's runs, why each holds or not, the claims matrix
- :mod:`.evidence` — dt = 1 ms runs, smaller thresholds, the linear analysis, the noise study
- :mod:`.readings` — the continuous reading (ladders of substeps), the delayed loop's analysis
- :mod:`.identify` — the unstated parameters fitted to the paper's numbers
- :mod:`.sampled_design` — what to do on a real 10 ms controller
- :mod:`.figures`, :mod:`.report` — the figures; example1.md / .html / .json
- :mod:`.study` — the study: :func:`reproduce`, and ``main`` for the command line
"""

from mtjsim.studies.paper_example1.cases import CASES, LABELS, PAPER_ENERGY_J, READING_LABELS, READINGS
from mtjsim.studies.paper_example1.claims import claims
from mtjsim.studies.paper_example1.evidence import high_frequency_rms
from mtjsim.studies.paper_example1.study import Options, reproduce

__all__ = ["CASES", "LABELS", "PAPER_ENERGY_J", "READINGS", "READING_LABELS", "Options", "claims",
           "high_frequency_rms", "reproduce"]
