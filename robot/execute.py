"""Execution of a grasp plan: reach, preshape, close, lift — planned and checked before any motion.

Phases (the paper's validation on the LWR 4+ with the DLR/HIT Hand II):

1. settle: the arm holds its home configuration (the object settles on its support);
2. reach: a minimum-jerk Cartesian path of the hand frame from the home pose to the pre-grasp
   pose, the plan's ``wrist_robot_base`` retracted ``approach_distance_m`` (20 s at 1 kHz by
   default), inverted by CLIK; the arm tracks the joint path. The retreat direction is the first of
   ``approach_directions`` (back along the palm's normal first) along which the opened hand keeps
   ``approach_clearance_m`` from the object and its stand, else the one that keeps the most; a
   direction whose approach takes the open hand into the table top (lower into it than the grasp
   pose itself) is never taken;
3. preshape: cubic joint paths of the hand from its open start posture to the plan's preshape
   opened (every flexion scaled towards its open limit, abductions as planned), as a guarded move
   (a finger that touches the object stops there). A planner's preshape may already touch the
   object (its collision tolerance allows it), and a hand that arrived in it would push a light
   object off its support: the hand comes in open. The opening is the least of
   ``HandControlSettings.opening`` whose hand keeps ``approach_clearance_m`` from the object and its
   stand along the whole approach (checked kinematically before any motion);
4. approach: a minimum-jerk straight line of the open hand onto the plan's wrist pose (the pose the
   wrist errors are measured at);
5. close: the contact-aware closing command (:mod:`synergrasp.robot.hand_control`): the planner's
   closing first turns the thumb's abduction to oppose the object (synthesis/closing.py), so the
   abductions go to the plan's closed ones at once (``MotionPlan.closing_preshape``); then all fingers
   together through the plan's preshape onto the object, each stopping where it presses with the
   grip force; it keeps running through the envelop, the lift and the hold;
5b. envelop: unless the palm already touches the object, a guarded move of the wrist from the
   palm towards the object (``envelop_speed_m_s``, at most ``envelop_max_m``, stopping when the palm
   touches; :meth:`Simulation.envelop`). A plan whose fingers closed on the object's far side only
   (its contacts all on one side, ε ≈ 0) pulls the object towards the palm and presses it into its
   support; nothing opposes them, and the object slides out once the support is gone. Advancing,
   the proximal links or the palm wrap its near side. This small motion is the one the arm makes
   without planning it beforehand (the later arm references are offset by it);
6. lift: a minimum-jerk path 10 cm straight up, then a hold; the object is lifted when it rose with
   the hand (≥ ``lift_tolerance`` of the lift), stayed in it through the hold (moved less than
   ``hold_tolerance_m`` relative to the hand) and still touches it. ``object_slip_m`` reports how
   far it moved in the hand between the end of closing and the end of the hold (settling, tilting).
   ``closing_hand_force_n`` is the net contact force (world, N) the hand exerts on the object at the
   end of closing, the part of the squeeze that its support takes (``closing_hand_force_to_weight``
   in object weights): fingers that close on one side of the object (no palm or thumb opposing
   them) press it into the support, and it slides out of them once the support is gone;
   ``hold_hand_force_n`` the same at the end of the hold (the object's weight, upwards, if held).
   ``contact_loads_closed`` / ``contact_loads_hold``: the object's contacts per touching geom at the
   end of closing and of the hold, each with its normal force and friction use (tangential over μ ×
   normal; 1: sliding on the edge of its friction cone), which show which links carry the load and
   how close each is to slipping. ``support_load_n``: the normal force the object's support (table,
   stand) carries at the end of the approach, of the closing and of the envelop (``approach``,
   ``closed``, ``enveloped``): the object's weight, then what the squeeze and the envelop press
   into the support.
7. disturbance: if lifted, with the arm holding and the closing command running, an external force
   of m·g on the object's centre of mass along +x, −x, +y, −y, +z, −z (world) in turn,
   ``disturbance_s`` each (MuJoCo's ``xfrc_applied``); the grasp passes if the object moves less
   than ``disturbance_move_m`` (2 cm) and turns less than ``disturbance_turn_rad`` (15°) relative to the
   hand in each, measured from its pose in the hand when the test began. The report's
   ``disturbance`` is {passed, per_axis, max_penetration_mm, contacts} (the last two: the closed
   grasp's deepest hand–object overlap and its number of hand–object contacts, at the end of
   closing); ``held`` is lifted and passed.

Physics sanity (``PhysicsLimits``, checked every few steps of every phase): a non-finite or diverged
state, the object through the table or flying off (an energy blow-up), or a contact overlapping
deeper than ``max_penetration_m`` makes the run unphysical: ``sim_ok`` false, ``sim_problem`` the
first such state in one line, and the execution fails as unphysical (``lifted`` and ``held``
false), not as a grasp that did not lift.

Everything the arm will do (reach and lift) is inverted and checked first: an unreachable pose, a
joint position or velocity limit, a singularity, or a hand below the table refuses the plan with
the reason before the simulation starts.

The report is ``synergrasp.execution/1`` (docs/formats.md). ``preshape_joint_error_rad`` is reached − planned
per hand joint over the last ``error_window_s`` of the preshape phase (mean, sd), "planned" being
the commanded (opened) preshape, which the report gives as ``preshape_commanded``; ``torques_nm`` the
hand's joint torques over the last ``error_window_s`` of the closing phase.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial.transform import Rotation

from synergrasp.checks import check_fields
from synergrasp.errors import FormatError, RobotError
from synergrasp.robot.arm import JOINT_NAMES as ARM_JOINTS, forward_kinematics, load_arm
from synergrasp.robot.clik import ClikSettings, JointPath, plan_joint_path
from synergrasp.hardware import default_mount, default_robot_base, load_hand
from synergrasp.robot.hand import JOINT_NAMES as HAND_JOINTS, posture_vector
from synergrasp.robot.hand_control import ClosingCommand, HandControlSettings, grip_force, opened_preshape
from synergrasp.robot.mjcf import SceneSettings
from synergrasp.robot.report import ExecutionReport
from synergrasp.robot.simulation import DISTURBANCE_AXES, ArmControlSettings, PhysicsLimits, Simulation
from synergrasp.robot.trajectory import cubic_joint_path, minimum_jerk_pose_path
from synergrasp.rotations import matrix_to_rpy, pose_matrix
from synergrasp.synthesis.plan import GraspPlan

#: Home: upper arm 30° forward, elbow 90°, hand level with fingers forward and the palm facing +Y,
#: turned 20° to the arm's right so the reach comes from the object's −Y side (deg in the comment:
#: A1 −20, A2 −30, E1 0, A3 90, A4 0, A5 30, A6 90).
HOME = tuple(np.radians([-20.0, -30.0, 0.0, 90.0, 0.0, 30.0, 90.0]).tolist())


@dataclass(frozen=True)
class ExecuteSettings:
    """How a plan is executed. Durations in s, rates in Hz, lengths in m."""

    reach_duration_s: float = 20.0
    rate_hz: float = 1000.0
    settle_s: float = 0.3
    approach_distance_m: float = 0.06        # the pre-grasp pose: this far back from the plan's wrist pose
    #: retreat directions tried in turn (hand frame): back along the palm's normal first, then
    #: tilted back along the fingers and away from the thumb's side
    approach_directions: tuple = ((0.0, -1.0, 0.0), (-1.0, -1.0, 0.0), (0.0, -1.0, -1.0), (-1.0, -1.0, -1.0),
                                  (-1.0, 0.0, 0.0), (0.0, -1.0, 1.0))
    approach_duration_s: float = 1.5
    approach_clearance_m: float = 0.003      # the opened hand keeps this from the object and stand
    lift_height_m: float = 0.10
    lift_duration_s: float = 3.0
    hold_s: float = 1.0
    envelop_speed_m_s: float = 0.02          # the wrist's guarded advance after closing (0: none)
    envelop_max_m: float = 0.07              # at most this far, unless the palm touches first
    envelop_settle_s: float = 0.5
    error_window_s: float = 0.25
    home: tuple = HOME
    # the simulation starts where the reach ends (reset there; the reach is planned and checked but
    # not simulated): what a lift check of a candidate plan needs, at a tenth of the cost
    skip_reach: bool = False
    hand_start: tuple | None = None          # None: the software lower limits (an open hand)
    table_clearance_m: float = 0.0           # the hand's joints and tips must stay above z = this
    lift_tolerance: float = 0.8              # the object must rise ≥ this fraction of the lift
    hold_tolerance_m: float = 0.01           # and move ≤ this relative to the hand during the hold
    # the disturbance test after the hold: ``disturbance_force_weights`` × m·g along ±x, ±y, ±z in turn,
    # ``disturbance_s`` each; passed if the object moves < ``disturbance_move_m`` and turns <
    # ``disturbance_turn_rad`` relative to the hand (DexGraspBench's test, MuJoCo as here)
    disturbance_s: float = 1.0
    disturbance_force_weights: float = 1.0
    disturbance_move_m: float = 0.02
    disturbance_turn_rad: float = float(np.radians(15.0))
    limits: PhysicsLimits = field(default_factory=PhysicsLimits)
    clik: ClikSettings = field(default_factory=ClikSettings)
    hand: HandControlSettings = field(default_factory=HandControlSettings)
    scene: SceneSettings = field(default_factory=SceneSettings)
    arm_control: ArmControlSettings = field(default_factory=ArmControlSettings)

    def __post_init__(self):
        check_fields(self, RobotError, positive=("reach_duration_s", "rate_hz", "approach_duration_s", "lift_duration_s", "envelop_speed_m_s", "error_window_s",
                        "hold_tolerance_m", "disturbance_move_m", "disturbance_turn_rad"),
              non_negative=("settle_s", "approach_distance_m", "approach_clearance_m", "lift_height_m", "hold_s", "envelop_max_m",
                            "envelop_settle_s", "table_clearance_m", "disturbance_s", "disturbance_force_weights"),
              fractions=("lift_tolerance",))


@dataclass
class MotionPlan:
    """What the robot will do, checked: frames, the joint paths of every phase."""

    robot_base_world: np.ndarray   # (4, 4)
    mount: np.ndarray              # (4, 4) hand on flange
    wrist_planned: np.ndarray      # (4, 4) hand frame in the base frame
    pregrasp: np.ndarray           # (4, 4) the reach's goal, hand frame in the base frame
    reach: JointPath
    approach: JointPath
    lift: JointPath
    preshape_t: np.ndarray
    preshape_q: np.ndarray         # (P, 15)
    preshape_dq: np.ndarray
    hand_start: np.ndarray         # (15,)
    preshape: np.ndarray           # (15,) the plan's
    #: (15,) what the closing drives through: the plan's preshape with its closed posture's
    #: abductions (the planner's closing first turns the thumb's abduction to oppose the object,
    #: synthesis/closing.py; the executed closing does the same before the fingers flex)
    closing_preshape: np.ndarray
    preshape_open: np.ndarray      # (15,) the commanded preshape the hand approaches with
    opening: float                 # its flexion scale (1: the plan's preshape)
    approach_clearance_m: float    # least hand–object/stand distance along the approach
    clik_s: float


def _pose_dict(t: np.ndarray) -> dict:
    return {"xyz": t[:3, 3].tolist(), "rpy": matrix_to_rpy(t[:3, :3]).tolist()}


def _matrix(value, what: str) -> np.ndarray:
    try:
        m = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise FormatError(f"plan: {what} is not a 4x4 matrix") from None
    if m.shape != (4, 4) or not np.all(np.isfinite(m)):
        raise FormatError(f"plan: {what} must be a 4x4 matrix (row-major nested lists)")
    if not np.allclose(m[:3, :3] @ m[:3, :3].T, np.eye(3), atol=1e-6) or not np.allclose(m[3], [0, 0, 0, 1]):
        raise FormatError(f"plan: {what} is not a rigid transform")
    return m


def plan_frames(plan: GraspPlan) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(robot base in the world, mount, planned hand pose in the base frame), each (4, 4), checked.

    The plan's ``wrist_robot_base`` must agree with ``wrist_world`` and the base pose (1 mm, 0.1°).
    """
    settings = plan.settings
    base = settings.get("robot_base_world") or default_robot_base()   # a plan without one: the default
    try:
        base_world = pose_matrix(base["xyz"], base["rpy"])
    except (KeyError, TypeError, ValueError):
        raise FormatError("plan: settings.robot_base_world must be {xyz, rpy}") from None
    mount = _matrix(settings["mount"], "settings.mount") if "mount" in settings else default_mount()
    wb = plan.wrist_robot_base
    wrist_base = pose_matrix(wb["xyz"], wb["rpy"])
    ww = plan.wrist_world
    wrist_world = pose_matrix(ww["xyz"], ww["rpy"])
    implied = base_world @ wrist_base
    dp = np.linalg.norm(implied[:3, 3] - wrist_world[:3, 3])
    da = Rotation.from_matrix(implied[:3, :3].T @ wrist_world[:3, :3]).magnitude()
    if dp > 1e-3 or da > np.radians(0.1):
        raise RobotError(
            f"plan: wrist_robot_base disagrees with wrist_world and settings.robot_base_world "
            f"by {dp * 1e3:.1f} mm, {np.degrees(da):.2f}°"
        )
    if wrist_world[2, 3] < 0:
        raise RobotError(f"plan: the wrist is below the table (z = {wrist_world[2, 3]:.3f} m in the world)")
    return base_world, mount, wrist_base


class _KinematicScene:
    """The scene's model posed kinematically (no physics) to check postures before any motion."""

    def __init__(self, obj: dict, base_world: np.ndarray, mount: np.ndarray, scene: SceneSettings):
        import mujoco

        from synergrasp.robot.mjcf import build_model

        self._mj = mujoco
        self.model = m = build_model(obj, base_world, mount, scene)
        self.data = mujoco.MjData(m)
        self.arm_q = [m.joint(n).qposadr[0] for n in ARM_JOINTS]
        self.hand_q = [m.joint(n).qposadr[0] for n in HAND_JOINTS]
        self.dip_q = [m.joint(f"{n.split('_')[0]}_dip").qposadr[0] for n in HAND_JOINTS if n.endswith("_pip")]
        hand_bodies = {b for b in range(m.nbody) if m.body(b).name.split("_")[0] in
                       ("hand", "palm", "thumb", "index", "middle", "ring", "little")}
        self.hand_bodies = sorted(hand_bodies)
        self.hand_geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] in hand_bodies]
        # the object's geoms (a mesh: its convex parts) and the stand's
        self.targets = [int(g) for g in np.flatnonzero(m.geom_bodyid == m.body("object").id)]
        self.targets += [m.geom("stand").id] if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "stand") >= 0 else []
        self.tips = [m.site(f"{f}_tip").id for f in ("thumb", "index", "middle", "ring", "little")]
        self.table = m.geom("table").id

    def pose(self, q_arm: np.ndarray, q_hand: np.ndarray) -> None:
        d = self.data
        d.qpos[self.arm_q] = q_arm
        d.qpos[self.hand_q] = q_hand
        d.qpos[self.dip_q] = q_hand[2::3]
        self._mj.mj_kinematics(self.model, d)

    def lowest_point(self) -> float:
        d = self.data
        return float(np.concatenate([d.xpos[self.hand_bodies, 2], d.site_xpos[self.tips, 2]]).min())

    def clearance(self, limit: float = 0.05) -> float:
        """Least signed distance (m) of the hand's geoms to the object and its stand (≤ limit)."""
        mj, m, d = self._mj, self.model, self.data
        return min(mj.mj_geomDistance(m, d, g, t, limit, None) for g in self.hand_geoms for t in self.targets)

    def table_clearance(self, limit: float = 0.05) -> float:
        """Least signed distance (m) of the hand's geoms to the table top (≤ limit)."""
        mj, m, d = self._mj, self.model, self.data
        return min(mj.mj_geomDistance(m, d, g, self.table, limit, None) for g in self.hand_geoms)


def plan_motion(plan: GraspPlan, settings: ExecuteSettings | None = None) -> MotionPlan:
    """Plan every arm and hand path of the plan; raise before any motion if it cannot be done."""
    s = settings or ExecuteSettings()
    arm = load_arm()
    hand = load_hand()
    base_world, mount, wrist = plan_frames(plan)
    preshape = np.clip(posture_vector(plan.preshape, "plan: preshape"), hand.lower, hand.upper)
    hand_start = np.asarray(s.hand_start if s.hand_start is not None else hand.open_posture(), dtype=float)
    q_home = np.asarray(s.home, dtype=float)
    home_pose = forward_kinematics(q_home, arm) @ mount
    t0 = time.perf_counter()
    grasp_path = minimum_jerk_pose_path(home_pose, wrist, s.reach_duration_s, s.rate_hz)
    q_grasp = plan_joint_path(q_home, grasp_path, mount, s.clik, arm, "reach").q[-1]
    kin = _KinematicScene(plan.object, base_world, mount, s.scene)
    kin.pose(q_grasp, preshape)
    if kin.lowest_point() < s.table_clearance_m:
        raise RobotError(f"plan: the hand reaches below the table at the preshape (lowest point z = {kin.lowest_point():.3f} m)")
    best, into_table = None, False
    for direction in s.approach_directions:
        back = wrist[:3, :3] @ (np.asarray(direction, dtype=float) / np.linalg.norm(direction))
        pregrasp = wrist.copy()
        pregrasp[:3, 3] += s.approach_distance_m * back
        try:    # the approach's poses, planned backwards from the grasp (the hand's clearance is the same)
            retreat = plan_joint_path(q_grasp, minimum_jerk_pose_path(wrist, pregrasp, s.approach_duration_s, s.rate_hz),
                                      mount, s.clik, arm, "approach")
        except RobotError:
            continue
        for opening in s.hand.opening:
            q_open = opened_preshape(preshape, opening, hand)
            clearance, table = np.inf, np.inf
            for q in retreat.q[::max(len(retreat.q) // 15, 1)]:
                kin.pose(q, q_open)
                clearance = min(clearance, kin.clearance())
                table = min(table, kin.table_clearance())
            kin.pose(q_grasp, q_open)
            # the open hand comes in above the table: never lower into it than at the grasp itself
            # (a retreat with a downward component would start the hand inside the table top)
            if table < min(kin.table_clearance(), 0.0) - 1e-4:
                into_table = True
                continue
            if best is None or clearance > best[0] + 1e-9:
                best = (clearance, pregrasp, q_open, opening)
            if clearance >= s.approach_clearance_m:
                break
        if best is not None and best[0] >= s.approach_clearance_m:
            break
    if best is None:
        raise RobotError("approach: every pre-grasp pose around the plan's wrist pose puts the open hand into the table"
                         if into_table else "approach: no pre-grasp pose around the plan's wrist pose is reachable")
    clearance, pregrasp, q_open, opening = best
    reach_path = minimum_jerk_pose_path(home_pose, pregrasp, s.reach_duration_s, s.rate_hz)
    reach = plan_joint_path(q_home, reach_path, mount, s.clik, arm, "reach")
    approach_path = minimum_jerk_pose_path(pregrasp, wrist, s.approach_duration_s, s.rate_hz)
    approach = plan_joint_path(reach.q[-1], approach_path, mount, s.clik, arm, "approach")
    lift_goal = wrist.copy()
    lift_goal[:3, 3] += base_world[:3, :3].T @ np.array([0.0, 0.0, s.lift_height_m])   # straight up in the world
    lift_path = minimum_jerk_pose_path(wrist, lift_goal, s.lift_duration_s, s.rate_hz)
    lift = plan_joint_path(approach.q[-1], lift_path, mount, s.clik, arm, "lift")
    clik_s = time.perf_counter() - t0
    pt, pq, pdq = cubic_joint_path(hand_start, q_open, s.hand.preshape_duration_s, s.rate_hz)
    if np.abs(pdq).max() > hand.velocity_limit:
        raise RobotError(f"preshape: a hand joint would exceed {hand.velocity_limit} rad/s; lengthen the preshape")
    abduction = np.array([n.endswith("_abd") for n in HAND_JOINTS])
    closed = np.clip(posture_vector(plan.closed, "plan: closed"), hand.lower, hand.upper)
    closing_preshape = np.where(abduction, closed, preshape)
    return MotionPlan(base_world, mount, wrist, pregrasp, reach, approach, lift, pt, pq, pdq, hand_start, preshape,
                      closing_preshape, q_open, float(opening), float(clearance), clik_s)


def _mean_sd(values: np.ndarray, names) -> dict:
    return {n: {"mean": float(values[:, k].mean()), "sd": float(values[:, k].std())} for k, n in enumerate(names)}


def _accelerations(path: JointPath) -> np.ndarray:
    return np.gradient(path.dq, path.t, axis=0) if len(path.t) > 2 else np.zeros_like(path.dq)


def _wrist_errors(reached: np.ndarray, planned: np.ndarray) -> tuple[float, float]:
    dp = float(np.linalg.norm(reached[:3, 3] - planned[:3, 3]))
    da = float(Rotation.from_matrix(planned[:3, :3].T @ reached[:3, :3]).magnitude())
    return dp, da


def execute(plan: GraspPlan, settings: ExecuteSettings | None = None, sim: str = "mujoco") -> ExecutionReport:
    """Plan, then run the plan in MuJoCo (``sim="mujoco"``) or replay it kinematically (``"kinematic"``).
    The object's density is the plan's ``density_kg_m3`` when it has one (else the scene setting's)."""
    if sim not in ("mujoco", "kinematic"):
        raise RobotError(f"unknown simulation {sim!r}; choose mujoco or kinematic")
    s = settings or ExecuteSettings()
    if plan.density_kg_m3 is not None:
        s = replace(s, scene=replace(s.scene, object_density=float(plan.density_kg_m3)))
    motion = plan_motion(plan, s)
    if sim == "kinematic":
        return _kinematic(plan, motion, s)
    return _simulate(plan, motion, s)


def _report(motion: MotionPlan, q_arm_final, wrist_reached, preshape_err, torques, lifted, timings, log,
            **fields) -> ExecutionReport:
    dp, da = _wrist_errors(wrist_reached, motion.wrist_planned)
    return ExecutionReport(
        arm_joints={n: float(v) for n, v in zip(ARM_JOINTS, q_arm_final)},
        mount=motion.mount.tolist(),
        wrist_reached=_pose_dict(wrist_reached),
        wrist_planned=_pose_dict(motion.wrist_planned),
        wrist_position_error_m=dp,
        wrist_orientation_error_rad=da,
        preshape_joint_error_rad=preshape_err,
        torques_nm=torques,
        lifted=bool(lifted),
        timings=timings,
        motion=motion,
        log=log,
        **fields,
    )


def _approach_fields(motion: MotionPlan) -> dict:
    return {"preshape_commanded": {n: float(v) for n, v in zip(HAND_JOINTS, motion.preshape_open)},
            "preshape_opening": motion.opening, "approach_clearance_m": motion.approach_clearance_m}


def _kinematic(plan: GraspPlan, motion: MotionPlan, s: ExecuteSettings) -> ExecutionReport:
    """No physics: the joint paths as planned; the reached pose is the forward kinematics of the reach."""
    reached = forward_kinematics(motion.approach.q[-1]) @ motion.mount
    zero = {n: {"mean": 0.0, "sd": 0.0} for n in HAND_JOINTS}
    timings = {"clik_s": motion.clik_s, "simulate_s": 0.0, "sim_time_s": 0.0, "realtime_factor": None}
    extra = {"sim": "kinematic", "physics": False, "sim_ok": None, "sim_problem": None, "disturbance": None,
             "held": False,
             "clik_final_position_error_m": motion.approach.final_position_error,
             "clik_final_orientation_error_rad": motion.approach.final_orientation_error,
             **_approach_fields(motion)}
    return _report(motion, motion.lift.q[-1], reached, zero, {}, False, timings, None, **extra)


def lift_measures(object_closed, hand_closed, object_lifted, hand_lifted, object_end, hand_end) -> tuple[float, float, float]:
    """(rise, slip, drift) m of a lift: the object's rise from the end of closing to the end of the
    hold, how far it moved in the hand over that time, and over the hold alone. Object positions
    (3,) m and hand poses (4, 4) in the world at the end of closing, of the lift and of the hold."""
    def in_hand(obj, hand):
        return hand[:3, :3].T @ (obj - hand[:3, 3])

    rel_end = in_hand(object_end, hand_end)
    return (float(object_end[2] - object_closed[2]), float(np.linalg.norm(rel_end - in_hand(object_closed, hand_closed))),
            float(np.linalg.norm(rel_end - in_hand(object_lifted, hand_lifted))))


def _simulate(plan: GraspPlan, motion: MotionPlan, s: ExecuteSettings) -> ExecutionReport:
    scene = s.scene
    if abs(scene.timestep * s.rate_hz - 1.0) > 1e-9:
        scene = SceneSettings(**{**scene.__dict__, "timestep": 1.0 / s.rate_hz})
    t0 = time.perf_counter()
    reach = motion.reach
    q_start = reach.q[-1] if s.skip_reach else reach.q[0]
    sim = Simulation(plan.object, motion.robot_base_world, motion.mount, q_start, motion.hand_start,
                     scene, s.arm_control, s.hand, s.limits)
    build_s = time.perf_counter() - t0
    t1, c1 = time.perf_counter(), time.process_time()
    n_settle = int(round(s.settle_s * s.rate_hz))
    hold_arm = lambda q, n: (np.broadcast_to(q, (n, 7)), np.zeros((n, 7)), np.zeros((n, 7)))  # noqa: E731
    hold_hand = lambda q, n: (np.broadcast_to(q, (n, 15)), np.zeros((n, 15)))  # noqa: E731
    sim.follow(*hold_arm(q_start, n_settle), *hold_hand(motion.hand_start, n_settle), "settle")
    object_start = sim.object_position()
    if not s.skip_reach:
        n = len(reach.t)
        sim.follow(reach.q, reach.dq, _accelerations(reach), *hold_hand(motion.hand_start, n), "reach")
    stopped = sim.preshape(reach.q[-1], motion.preshape_q, motion.preshape_dq)
    window = max(int(round(s.error_window_s * s.rate_hz)), 1)
    lg = sim.log
    pre = np.asarray(lg.q_hand[-window:]) - motion.preshape_open
    approach = motion.approach
    n = len(approach.t)
    q_open = motion.preshape_open
    sim.follow(approach.q, approach.dq, _accelerations(approach), *hold_hand(q_open, n), "approach")
    base_inv = np.linalg.inv(motion.robot_base_world)
    wrist_reached = base_inv @ sim.hand_pose_world()
    support = {"approach": sim.support_load()}
    q_arm_reached = sim.arm_joints()
    q_hold_arm = approach.q[-1]
    grip = grip_force(s.hand, float(sim.model.body_mass[sim.object_body]), scene.friction)
    command = ClosingCommand(q_open, motion.closing_preshape, grip, s.hand, load_hand())
    n = int(round(s.hand.closing_duration_s * s.rate_hz))
    sim.grasp(*hold_arm(q_hold_arm, n), command, "close")
    support["closed"] = sim.support_load()
    envelop_travel, palm_touched = (sim.envelop(q_hold_arm, command, s.envelop_speed_m_s, s.envelop_max_m,
                                                int(round(s.envelop_settle_s * s.rate_hz)))
                                    if s.envelop_speed_m_s > 0 else (0.0, False))
    support["enveloped"] = sim.support_load()
    torques = np.asarray(lg.tau_hand[-window:])
    closed_links = sim.touching_links()
    closed_contacts, closed_penetration = sim.hand_object_contacts()
    closed_loads = sim.contact_loads()
    hand_force = sim.hand_force_on_object()      # what the squeeze leaves for the support to carry
    closed_posture = sim.hand_joints()
    object_closed = sim.object_position()
    hand_closed = sim.hand_pose_world()
    lift = motion.lift
    sim.grasp(lift.q, lift.dq, _accelerations(lift), command, "lift")
    hand_lifted, object_lifted = sim.hand_pose_world(), sim.object_position()
    n = int(round(s.hold_s * s.rate_hz))
    sim.grasp(*hold_arm(lift.q[-1], n), command, "hold")
    object_end = sim.object_position()
    hold_force = sim.hand_force_on_object()
    hold_loads = sim.contact_loads()
    hand_end = sim.hand_pose_world()
    rise, slip, drift = lift_measures(object_closed, hand_closed, object_lifted, hand_lifted, object_end, hand_end)
    lifted = (rise >= s.lift_tolerance * s.lift_height_m and drift <= s.hold_tolerance_m
              and bool(sim.touching_links()) and sim.problem is None)
    mass = float(sim.model.body_mass[sim.object_body])
    per_axis = []
    if lifted:     # a dropped object has nothing left to disturb
        per_axis = sim.disturb(lift.q[-1], command, s.disturbance_force_weights * mass * 9.81,
                               int(round(s.disturbance_s * s.rate_hz)), s.disturbance_move_m, s.disturbance_turn_rad)
    simulate_s, simulate_cpu_s = time.perf_counter() - t1, time.process_time() - c1
    sim_ok = sim.problem is None
    lifted = lifted and sim_ok
    disturbance = {"passed": bool(lifted and len(per_axis) == len(DISTURBANCE_AXES) and all(a["passed"] for a in per_axis)),
                   "per_axis": per_axis,
                   "max_penetration_mm": closed_penetration * 1e3, "contacts": closed_contacts,
                   "force_n": s.disturbance_force_weights * mass * 9.81, "duration_s": s.disturbance_s}
    sim_time = sim.time
    timings = {
        "clik_s": motion.clik_s, "build_s": build_s, "simulate_s": simulate_s, "sim_time_s": sim_time,
        "realtime_factor": sim_time / simulate_s if simulate_s > 0 else None,
        # the same on this process's CPU time: what the machine gives when no other job shares it
        "realtime_factor_cpu": sim_time / simulate_cpu_s if simulate_cpu_s > 0 else None,
    }
    extra = {
        "sim": "mujoco", "physics": True,
        "sim_ok": sim_ok, "sim_problem": sim.problem,
        "disturbance": disturbance, "held": disturbance["passed"],
        "arm_joints_reached": {n: float(v) for n, v in zip(ARM_JOINTS, q_arm_reached)},
        "closed_posture": {n: float(v) for n, v in zip(HAND_JOINTS, closed_posture)},
        "preshape_stopped_fingers": stopped,
        "closed_links": closed_links,
        "fingers_in_contact": command.fingers_in_contact,
        "object_mass_kg": mass,
        "envelop_travel_m": envelop_travel,
        "envelop_palm_contact": palm_touched,
        "closing_hand_force_n": hand_force.tolist(),
        "closing_hand_force_to_weight": float(np.linalg.norm(hand_force)
                                              / (mass * 9.81)),
        "hold_hand_force_n": hold_force.tolist(),
        "contact_loads_closed": closed_loads,
        "support_load_n": support,
        "contact_loads_hold": hold_loads,
        "grip_force_n": grip,
        "object_rise_m": rise,
        "object_slip_m": slip,
        "object_hold_drift_m": drift,
        "object_moved_before_lift_m": float(np.linalg.norm(object_closed - object_start)),
        "clik_final_position_error_m": approach.final_position_error,
        "clik_final_orientation_error_rad": approach.final_orientation_error,
        **_approach_fields(motion),
    }
    return _report(motion, sim.arm_joints(), wrist_reached, _mean_sd(pre, HAND_JOINTS),
                   _mean_sd(torques, HAND_JOINTS), lifted, timings, lg.arrays(), **extra)
