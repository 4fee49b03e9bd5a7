"""Datasets: the grasp-type catalogue, the synthetic session generator, package data.

What a user imports::

    from synergrasp.datasets import GRASP_TYPES, SessionSpec, GeneratorSettings, generate_session
"""

from synergrasp.datasets.evaluation import compare_trajectory
from synergrasp.datasets.generator import GeneratedSession, GeneratorSettings, SessionSpec, generate_session, iter_generate, study_specs
from synergrasp.datasets.grasptypes import GRASP_TYPES, STYLES, GraspStyle
from synergrasp.datasets.truth import Truth, read_truth

__all__ = ["GRASP_TYPES", "STYLES", "GeneratedSession", "GeneratorSettings", "GraspStyle", "SessionSpec", "Truth",
           "compare_trajectory", "generate_session", "iter_generate", "read_truth", "study_specs"]
