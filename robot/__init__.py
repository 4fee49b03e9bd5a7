"""Robot: arm kinematics, CLIK, trajectories, hand control, simulation, trajectory export.

What a user imports::

    from synergrasp.robot import execute, verified_plan, ExecutionReport, ExecuteSettings
"""

from synergrasp.robot.execute import ExecuteSettings, execute, plan_motion
from synergrasp.robot.export import write_csv, write_mcap
from synergrasp.robot.hand_urdf import hand_urdf, write_hand_urdf
from synergrasp.robot.plans import handbuilt_plan
from synergrasp.robot.report import ExecutionReport
from synergrasp.robot.rollout import RolloutOutcome, RolloutSettings, rollout_executions
from synergrasp.robot.verify import VerifySettings, verified_plan
from synergrasp.synthesis.plan import Verification

__all__ = ["ExecuteSettings", "ExecutionReport", "RolloutOutcome", "RolloutSettings", "Verification", "VerifySettings",
           "execute", "hand_urdf", "handbuilt_plan", "plan_motion", "rollout_executions", "verified_plan", "write_csv",
           "write_hand_urdf", "write_mcap"]
