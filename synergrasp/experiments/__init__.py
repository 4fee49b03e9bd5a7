"""The paper's experiments (Cordella, Zollo et al.), reproduced in simulation: its five synthesis cases, the wrist against
the fixed wrist, and the counterparts of its robot validation (Figs. 7, 9, 10); each claim checked.

Every case runs over several seeds (``ExperimentSettings.seeds``) and both validation objects, so
that each verdict rests on medians, not on one run. Each case is one function returning plain dicts
(JSON-ready); :func:`claims` turns them into verdicts by the numeric criteria stated with each
claim; :func:`write_report` writes ``report.md``, ``results.json`` and the plots. Everything but
the timings (keys ending in ``_ms`` or ``_s``) is deterministic for a seed.

Choices where the paper is silent (stated in the report too):

- Case 1 passes the hand–object distance to the planner as ``PlannerSettings.distance_m``;
- the fixed wrist of the wrist-against-fixed-wrist comparison is the free-wrist result (same
  object, same number of iterations) nearest the mean of all free-wrist results (position
  distance + 5 cm per radian of rotation): a typical pose beside the object that a user would
  choose from experience, and one where some hand posture is known to be collision-free (the
  mean pose itself often collides);
- the closing distance is the Euclidean norm of (closed − preshape) over the hand's 15 joints (rad);
- the robot trials place the object at a random point of a 5 cm × 10 cm patch of the table the
  arm reaches (x −0.05…0 m, y −0.05…+0.05 m from the catalogue placement) and plan with the
  trial's seed; a plan the robot refuses (unreachable, a joint limit) is reported as such.
"""
from __future__ import annotations

from synergrasp.experiments.cases import CASES, Runner, closing_distance, summarise, trace_iterations, typical_pose
from synergrasp.experiments.claims import claims
from synergrasp.experiments.paper import deterministic_view, run_paper
from synergrasp.experiments.plots import write_plots
from synergrasp.experiments.report import render_markdown, write_report
from synergrasp.experiments.settings import FORMAT, ExperimentSettings

__all__ = [
    "CASES", "FORMAT", "ExperimentSettings", "Runner", "claims", "closing_distance", "deterministic_view", "render_markdown",
    "run_paper", "summarise", "trace_iterations", "typical_pose", "write_plots", "write_report",
]
