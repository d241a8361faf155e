"""The study kit: what every study is built on.

- :mod:`.claims` — :class:`Claim` (statement, criterion, cases, figure, verdict, why), :func:`judge` (the
  one place a verdict is given: incomplete or unconverged runs and figures at a limit every case shares make
  a claim not measurable; a verdict a measurement choice decides shows both), :class:`ClaimsMatrix`
  (claims × readings) and its one printer :func:`matrix_lines`
- :mod:`.runner` — :func:`execute` (a plan run; an interrupt stops the study, once, here) and
  :class:`CaseRunner` (a study's cases, in order or in a process pool; which completed; progress on stderr)
- :mod:`.report` — :func:`write_report` (NAME.md / .html / .json), :func:`md_table`, :func:`jsonable`
- :mod:`.figures` — error grids, torques, the regulating factor
- :mod:`.outcome` — :class:`Outcome` (what a study hands the CLI), :func:`print_outcome`, :func:`study_folder`
- the registry (:mod:`mtjsim.studies.registry`, outside the kit so that ``mtjsim --help`` stays light): a
  study is a module with ``main(args)`` plus one registration there
"""

from mtjsim.studies.kit.claims import (
    FAILS,
    HOLDS,
    UNMEASURABLE,
    Alternative,
    Claim,
    ClaimsMatrix,
    at_one_limit,
    judge,
    matrix_lines,
    verdict_text,
)
from mtjsim.studies.kit.outcome import Outcome, print_outcome, study_folder
from mtjsim.studies.kit.report import figure_lines, jsonable, md_table, write_report
from mtjsim.studies.kit.runner import CaseRunner, StudyProgress, completed, did_not_complete, execute, pick, transport

__all__ = ["FAILS", "HOLDS", "UNMEASURABLE", "Alternative", "CaseRunner", "Claim", "ClaimsMatrix", "Outcome",
           "StudyProgress", "at_one_limit", "completed", "did_not_complete", "execute", "figure_lines", "jsonable",
           "judge", "matrix_lines", "md_table", "pick", "print_outcome", "study_folder", "transport", "verdict_text",
           "write_report"]
