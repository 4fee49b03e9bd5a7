"""Synthesis: objects and their catalogue, quality, collisions, annealing, closing (the hand: synergrasp.robot_hand).

What a user imports::

    from synergrasp.synthesis import plan, candidates, PlannerSettings, load_synergies, catalogue_scene
"""

from synergrasp.synthesis.annealing import AnnealSettings
from synergrasp.synthesis.objects import Box, Cylinder, Mesh, Scene, Sphere, catalogue_scene, load_mesh, mesh_scene
from synergrasp.synthesis.plan import GraspPlan, Verification, load_plan, save_plan
from synergrasp.synthesis.planner import PlannerSettings, candidates, load_synergies, plan
from synergrasp.synthesis.selection import SelectionSettings

__all__ = ["AnnealSettings", "Box", "Cylinder", "GraspPlan", "Mesh", "PlannerSettings", "Scene", "SelectionSettings", "Sphere", "Verification", "candidates",
           "catalogue_scene", "load_mesh", "load_plan", "load_synergies", "mesh_scene", "plan", "save_plan"]
