"""MuJoCo simulation of an execution: the physics moves the arm, the hand and the object.

Every control step (``mj_step1`` → torques → ``mj_step2``, so the torques see the current state):

- arm: computed-torque control on the motors, τ = M_aa (q̈_r + Kd ė + Kp e) + b_a − p_a, with M_aa
  the arm block of the joint-space inertia (``mj_mulM``), b_a the bias forces (gravity, Coriolis)
  and p_a the passive joint damping;
- hand: the PD torques of :mod:`synergrasp.robot.hand_control` with bias feed-forward;
- the object is a free body moved only by contacts and gravity. Joint positions are written once,
  at the reset; never afterwards.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from synergrasp.checks import check_fields
from synergrasp.errors import RobotError
from synergrasp.hardware import load_hand
from synergrasp.robot.hand import FINGERS, JOINT_NAMES as HAND_JOINTS
from synergrasp.robot.hand_control import ClosingCommand, HandControlSettings, gains, pd_torque
from synergrasp.robot.mjcf import SceneSettings, build_mjcf


@dataclass(frozen=True)
class ArmControlSettings:
    """Computed-torque gains (1/s², 1/s): a critically damped 30 rad/s error dynamics."""

    kp: float = 900.0
    kd: float = 60.0

    def __post_init__(self):
        check_fields(self, RobotError, positive=("kp", "kd"))


@dataclass
class PhysicsLimits:
    """What a physical run stays within; a run that leaves them is unphysical (a solver blow-up or a
    tunnelling contact), which an execution reports as such rather than as a grasp that failed.
    Checked every ``every_steps`` control steps."""

    max_penetration_m: float = 0.010      # deepest contact overlap (a grip ≈ 1-2 mm, a dropped object's impact ≈ 6 mm)
    below_table_m: float = 0.01           # the object's centre this far below the table top: through it or off its edge
    max_object_speed_m_s: float = 5.0     # a drop from the lift height reaches 1.6 m/s
    max_object_spin_rad_s: float = 200.0
    every_steps: int = 10


#: The disturbance test's directions (world frame), in the order they are applied.
DISTURBANCE_AXES = {"+x": (1.0, 0.0, 0.0), "-x": (-1.0, 0.0, 0.0), "+y": (0.0, 1.0, 0.0), "-y": (0.0, -1.0, 0.0),
                    "+z": (0.0, 0.0, 1.0), "-z": (0.0, 0.0, -1.0)}


@dataclass
class SimLog:
    """Per-step records: time (s), joints and velocities of the arm (7) and the hand (15), the motor
    torques applied (after MuJoCo's clamping to the control range), the object's position (3)."""

    t: list = field(default_factory=list)
    q_arm: list = field(default_factory=list)
    dq_arm: list = field(default_factory=list)
    q_hand: list = field(default_factory=list)
    dq_hand: list = field(default_factory=list)
    tau_arm: list = field(default_factory=list)
    tau_hand: list = field(default_factory=list)
    object_pos: list = field(default_factory=list)
    phase: list = field(default_factory=list)

    def arrays(self) -> dict:
        return {k: np.asarray(v) for k, v in self.__dict__.items()}


class Simulation:
    """The scene of one plan, reset to the start joints; step it with references."""

    def __init__(self, obj: dict, robot_base_world: np.ndarray, mount: np.ndarray, q_arm0: np.ndarray,
                 q_hand0: np.ndarray, scene: SceneSettings | None = None, arm_control: ArmControlSettings | None = None,
                 hand_control: HandControlSettings | None = None, limits: PhysicsLimits | None = None,
                 model=None):
        """``model``: an already compiled scene of the same plan (robot/rollout.py's servo scene),
        else it is built from the object, base and mount."""
        import mujoco

        self._mj = mujoco
        self.scene = scene or SceneSettings()
        self.model = model if model is not None else mujoco.MjModel.from_xml_string(
            build_mjcf(obj, robot_base_world, mount, self.scene))
        self.data = mujoco.MjData(self.model)
        self.dt = float(self.model.opt.timestep)
        self.arm_control = arm_control or ArmControlSettings()
        self.hand_settings = hand_control or HandControlSettings()
        self.kp_hand, self.kd_hand = gains(self.hand_settings)
        self.hand = load_hand()
        m = self.model
        jq = lambda name: int(m.joint(name).qposadr[0])  # noqa: E731
        jv = lambda name: int(m.joint(name).dofadr[0])  # noqa: E731
        self.arm_q = np.array([jq(f"a{i}") for i in range(1, 8)])
        self.arm_v = np.array([jv(f"a{i}") for i in range(1, 8)])
        self.hand_q = np.array([jq(n) for n in HAND_JOINTS])
        self.hand_v = np.array([jv(n) for n in HAND_JOINTS])
        self.pip_v = np.array([jv(f"{f}_pip") for f in FINGERS])
        self.dip_v = np.array([jv(f"{f}_dip") for f in FINGERS])
        self.pip_in_hand = np.array([HAND_JOINTS.index(f"{f}_pip") for f in FINGERS])
        self.arm_u = np.array([m.actuator(f"m_a{i}").id for i in range(1, 8)])
        self.hand_u = np.array([m.actuator(f"m_{n}").id for n in HAND_JOINTS])
        self.object_body = m.body("object").id
        # every geom of the object's body (a mesh object is several convex parts)
        self.object_geoms = frozenset(int(g) for g in np.flatnonzero(m.geom_bodyid == self.object_body))
        self.object_dof = int(m.body_dofadr[self.object_body])
        self.limits = limits or PhysicsLimits()
        self.problem: str | None = None    # the first unphysical state seen (None: the run is physical)
        self._steps = 0
        self.hand_site = m.site("hand_frame").id
        self.base_body = m.body("lwr_base").id
        # geom id -> (finger index, 0 proximal / 1 medial or distal), palm -> (-1, 0)
        self.finger_geoms = {}
        for k, f in enumerate(FINGERS):
            self.finger_geoms[m.geom(f"{f}_mcp_link").id] = (k, 0)
            self.finger_geoms[m.geom(f"{f}_pip_link").id] = (k, 1)
            self.finger_geoms[m.geom(f"{f}_dip_link").id] = (k, 1)
        self.palm_geoms = {m.geom("palm_box").id}
        self.support_geoms = {g for g in range(m.ngeom) if m.geom(g).name == "table" or m.geom(g).name.startswith("stand")}
        self._vec = np.zeros(m.nv)
        self._res = np.zeros(m.nv)
        self._wrench = np.zeros(6)
        self.log = SimLog()
        self.arm_offset = np.zeros(7)      # rad: added to every arm reference once the wrist enveloped
        self.reset(q_arm0, q_hand0)

    def reset(self, q_arm: np.ndarray, q_hand: np.ndarray) -> None:
        """Put the robot at its start joints at rest (the only time joint positions are written)."""
        mj = self._mj
        mj.mj_resetData(self.model, self.data)
        self.data.qpos[self.arm_q] = q_arm
        self.data.qpos[self.hand_q] = q_hand
        for f in FINGERS:
            self.data.qpos[self.model.joint(f"{f}_dip").qposadr[0]] = q_hand[HAND_JOINTS.index(f"{f}_pip")]
        mj.mj_forward(self.model, self.data)

    # state -----------------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return float(self.data.time)

    def arm_joints(self) -> np.ndarray:
        return self.data.qpos[self.arm_q].copy()

    def hand_joints(self) -> np.ndarray:
        return self.data.qpos[self.hand_q].copy()

    def object_position(self) -> np.ndarray:
        return self.data.xpos[self.object_body].copy()

    def hand_pose_world(self) -> np.ndarray:
        """(4, 4) the hand frame in the world."""
        out = np.eye(4)
        out[:3, :3] = self.data.site_xmat[self.hand_site].reshape(3, 3)
        out[:3, 3] = self.data.site_xpos[self.hand_site]
        return out

    def contacts(self) -> tuple[np.ndarray, np.ndarray, bool]:
        """Which fingers touch the object with their proximal / medial-distal links (5,) bool, and the palm."""
        prox = np.zeros(len(FINGERS), dtype=bool)
        dist = np.zeros(len(FINGERS), dtype=bool)
        palm = False
        d = self.data
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            if g1 in self.object_geoms:
                other = g2
            elif g2 in self.object_geoms:
                other = g1
            else:
                continue
            if other in self.finger_geoms:
                k, part = self.finger_geoms[other]
                (dist if part else prox)[k] = True
            elif other in self.palm_geoms:
                palm = True
        return prox, dist, palm

    def finger_forces(self) -> tuple[np.ndarray, np.ndarray]:
        """Contact normal forces (N) on each finger's proximal and medial/distal links, (5,) each:
        from the object and from whatever else they press on (stand, table)."""
        prox = np.zeros(len(FINGERS))
        dist = np.zeros(len(FINGERS))
        d = self.data
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            link = g1 if g1 in self.finger_geoms else g2 if g2 in self.finger_geoms else None
            if link is None:
                continue
            self._mj.mj_contactForce(self.model, d, i, self._wrench)
            k, part = self.finger_geoms[link]
            (dist if part else prox)[k] += self._wrench[0]
        return prox, dist

    def hand_force_on_object(self) -> np.ndarray:
        """(3,) N in the world: the net contact force the hand's links and palm exert on the object."""
        total = np.zeros(3)
        for c, other, wrench in self._object_contacts():
            if other not in self.finger_geoms and other not in self.palm_geoms:
                continue
            force = c.frame.reshape(3, 3).T @ wrench[:3]      # on geom2, in the world
            total += force if int(c.geom2) in self.object_geoms else -force
        return total

    def _object_contacts(self):
        """(contact, the other geom's id, its contact wrench (6,) in the contact frame) for each of
        the object's contacts now (the wrench array is reused: read it before the next item)."""
        d = self.data
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            if g1 not in self.object_geoms and g2 not in self.object_geoms:
                continue
            self._mj.mj_contactForce(self.model, d, i, self._wrench)
            yield c, (g2 if g1 in self.object_geoms else g1), self._wrench

    def contact_loads(self, min_normal_n: float = 0.05) -> dict:
        """The object's contacts now, per touching geom (hand links, palm, table, stand):
        {name: {"normal_n": summed normal force (N), "friction_use": the largest |tangential| /
        (μ · normal) of its contacts}}. A friction use of 1 is a contact sliding on the edge of its
        friction cone; contacts pressing with less than ``min_normal_n`` are left out."""
        loads = {}
        for c, other, wrench in self._object_contacts():
            normal = float(wrench[0])
            if normal < min_normal_n:
                continue
            name = self.model.geom(other).name
            use = float(np.hypot(wrench[1], wrench[2]) / (c.friction[0] * normal))
            entry = loads.setdefault(name, {"normal_n": 0.0, "friction_use": 0.0})
            entry["normal_n"] += normal
            entry["friction_use"] = max(entry["friction_use"], use)
        return loads

    def support_load(self) -> float:
        """N: the normal force the object's support (the table, its stand) carries now."""
        return float(sum(w[0] for _, other, w in self._object_contacts() if other in self.support_geoms))

    def touching_links(self) -> list[str]:
        """Names of the hand geoms that touch the object now."""
        names = []
        for i in range(self.data.ncon):
            c = self.data.contact[i]
            for a, b in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
                if a in self.object_geoms and (b in self.finger_geoms or b in self.palm_geoms):
                    names.append(self.model.geom(int(b)).name)
        return sorted(set(names))

    def hand_object_contacts(self) -> tuple[int, float]:
        """(number of contacts between the hand and the object now, the deepest one's penetration, m ≥ 0)."""
        count, deepest = 0, 0.0
        hand = self.finger_geoms.keys() | self.palm_geoms
        d = self.data
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            if (g1 in self.object_geoms and g2 in hand) or (g2 in self.object_geoms and g1 in hand):
                count += 1
                deepest = max(deepest, -float(c.dist))
        return count, deepest

    def object_in_hand(self) -> tuple[np.ndarray, np.ndarray]:
        """The object's position (3,) m and orientation (3, 3) in the hand frame."""
        hand = self.hand_pose_world()
        rot = self.data.xmat[self.object_body].reshape(3, 3)
        return hand[:3, :3].T @ (self.data.xpos[self.object_body] - hand[:3, 3]), hand[:3, :3].T @ rot

    def _check_physics(self) -> None:
        """Record the first unphysical state: non-finite or diverged state, the object below the table
        top (through it, or flung off its edge) or flying off, a contact overlapping deeper than the limit."""
        mj, d, lim = self._mj, self.data, self.limits
        t = d.time
        if not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()):
            self.problem = f"non-finite state (NaN or inf) at t = {t:.3f} s"
        elif any(d.warning[w].number > 0 for w in (mj.mjtWarning.mjWARN_BADQPOS, mj.mjtWarning.mjWARN_BADQVEL,
                                                   mj.mjtWarning.mjWARN_BADQACC)):
            self.problem = f"the simulation diverged (non-finite or huge state, reset by MuJoCo) by t = {t:.3f} s"
        elif d.xpos[self.object_body, 2] < -lim.below_table_m:
            self.problem = (f"the object is below the table top (z = {d.xpos[self.object_body, 2]:.3f} m at t = {t:.3f} s): "
                            f"it went through the table or off its edge")
        else:
            v = d.qvel[self.object_dof:self.object_dof + 6]
            speed, spin = float(np.linalg.norm(v[:3])), float(np.linalg.norm(v[3:]))
            if speed > lim.max_object_speed_m_s or spin > lim.max_object_spin_rad_s:
                self.problem = (f"energy blow-up: the object moves at {speed:.1f} m/s, {spin:.0f} rad/s "
                                f"at t = {t:.3f} s")
            elif d.ncon:
                dist = d.contact.dist[:d.ncon]
                k = int(np.argmin(dist))
                if -dist[k] > lim.max_penetration_m:
                    c = d.contact[k]
                    names = " and ".join(self.model.geom(int(g)).name or f"geom {int(g)}" for g in (c.geom1, c.geom2))
                    self.problem = (f"penetration of {-dist[k] * 1e3:.1f} mm between {names} (limit "
                                    f"{lim.max_penetration_m * 1e3:.1f} mm) at t = {t:.3f} s")

    def disturb(self, qa_hold: np.ndarray, command: ClosingCommand, force_n: float, steps: int, max_move_m: float,
                max_turn_rad: float, sample_every: int = 10) -> list[dict]:
        """The disturbance test: with the arm holding ``qa_hold`` and the closing command running, a
        force of ``force_n`` (N, world frame) on the object's centre of mass along each of
        :data:`DISTURBANCE_AXES` in turn, ``steps`` control steps each. Returns per axis the largest
        displacement (m) and rotation (rad) of the object relative to the hand, measured from its
        pose in the hand when the test began (so drift accumulates over the axes), and whether it stayed
        under ``max_move_m`` and ``max_turn_rad``; the test stops at the first axis that fails (the
        axes not tried are left out)."""
        p0, r0 = self.object_in_hand()
        zeros = np.zeros((sample_every, 7))
        arm = np.broadcast_to(qa_hold, (sample_every, 7))
        out = []
        try:
            for name, axis in DISTURBANCE_AXES.items():
                self.data.xfrc_applied[self.object_body, :3] = force_n * np.asarray(axis)
                moved = turned = 0.0
                for _ in range(max(steps // sample_every, 1)):
                    self.grasp(arm, zeros, zeros, command, f"disturb {name}")
                    p, r = self.object_in_hand()
                    moved = max(moved, float(np.linalg.norm(p - p0)))
                    turned = max(turned, float(Rotation.from_matrix(r0.T @ r).magnitude()))
                    if moved >= max_move_m or turned >= max_turn_rad:
                        break
                passed = bool(moved < max_move_m and turned < max_turn_rad)
                out.append({"axis": name, "moved_m": moved, "turned_rad": turned, "passed": passed})
                if not passed:   # the grasp has failed; pushing a lost object on would only throw it about
                    break
        finally:
            self.data.xfrc_applied[self.object_body] = 0.0
        return out

    # stepping --------------------------------------------------------------------------------------
    def step(self, qa_ref, dqa_ref, ddqa_ref, qh_ref, dqh_ref, phase: str = "") -> None:
        """One control step: torques from the references and the current state, then integrate."""
        mj, m, d = self._mj, self.model, self.data
        mj.mj_step1(m, d)
        qa, dqa = d.qpos[self.arm_q], d.qvel[self.arm_v]
        acc = ddqa_ref + self.arm_control.kd * (dqa_ref - dqa) + self.arm_control.kp * (qa_ref - qa)
        self._vec[self.arm_v] = acc
        mj.mj_mulM(m, d, self._res, self._vec)
        bias = d.qfrc_bias
        ff = bias[self.hand_v]
        ff[self.pip_in_hand] += bias[self.dip_v]
        d.ctrl[self.arm_u] = self._res[self.arm_v] + bias[self.arm_v] - d.qfrc_passive[self.arm_v]
        d.ctrl[self.hand_u] = pd_torque(d.qpos[self.hand_q], d.qvel[self.hand_v], qh_ref, dqh_ref, self.kp_hand,
                                        self.kd_hand, self.hand.effort, ff)
        mj.mj_step2(m, d)
        self._steps += 1
        if self.problem is None and self._steps % self.limits.every_steps == 0:
            self._check_physics()
        lg = self.log
        lg.t.append(d.time)
        lg.q_arm.append(d.qpos[self.arm_q])
        lg.dq_arm.append(d.qvel[self.arm_v])
        lg.q_hand.append(d.qpos[self.hand_q])
        lg.dq_hand.append(d.qvel[self.hand_v])
        force = d.actuator_force
        lg.tau_arm.append(force[self.arm_u])
        lg.tau_hand.append(force[self.hand_u])
        lg.object_pos.append(d.xpos[self.object_body].copy())
        lg.phase.append(phase)

    def follow(self, qa, dqa, ddqa, qh, dqh, phase: str) -> None:
        """Step through sampled references (N, 7) / (N, 15), one sample per control step."""
        for k in range(len(qa)):
            self.step(qa[k], dqa[k], ddqa[k], qh[k], dqh[k], phase)

    def preshape(self, qa_hold: np.ndarray, qh: np.ndarray, dqh: np.ndarray) -> list[str]:
        """Follow the hand's preshape path (N, 15) with the arm held; a guarded move: a finger that
        touches the object stops where it is (its references freeze), so a preshape that ends at the
        surface does not push a light object off its support. Returns the fingers stopped."""
        zero = np.zeros(7)
        frozen = np.zeros(len(FINGERS), dtype=bool)
        hold = np.zeros(15)
        still = np.zeros(15)
        for k in range(len(qh)):
            prox, dist, _ = self.contacts()
            touched = (prox | dist) & ~frozen
            if touched.any():
                q_now = self.data.qpos[self.hand_q]
                for f in np.flatnonzero(touched):
                    hold[3 * f:3 * f + 3] = q_now[3 * f:3 * f + 3]
                frozen |= touched
            mask = np.repeat(frozen, 3)
            self.step(qa_hold, zero, zero, np.where(mask, hold, qh[k]), np.where(mask, still, dqh[k]), "preshape")
        return [f for k, f in enumerate(FINGERS) if frozen[k]]

    def grasp(self, qa, dqa, ddqa, command: ClosingCommand, phase: str) -> None:
        """Step through arm references (N, 7) while the closing command drives the hand from the
        contact forces it measures each step (closing with the arm held, then lifting and holding).
        The arm references are offset by ``arm_offset`` (the wrist's advance in :meth:`envelop`)."""
        for k in range(len(qa)):
            q_ref, dq_ref = command.update(self.dt, self.data.qpos[self.hand_q], *self.finger_forces())
            self.step(qa[k] + self.arm_offset, dqa[k], ddqa[k], q_ref, dq_ref, phase)

    def envelop(self, qa_hold: np.ndarray, command: ClosingCommand, speed: float, max_travel: float,
                settle_steps: int) -> tuple[float, bool]:
        """A guarded move of the wrist after the fingers closed: the hand frame advances at ``speed``
        (m/s, orientation kept, the arm's Jacobian inverted each step) from the palm's centre towards
        the object's, never downwards, the closing command still running, until the palm touches the
        object or ``max_travel`` (m); then it holds ``settle_steps`` steps (no move at all if the palm
        touches already). Fingers closed around the far side of an object pull it only towards the palm, and the support takes that pull; advancing, the
        hand wraps its proximal links (or the palm) round the object's near side, which opposes them.
        Returns (travel m, whether the palm touched); ``arm_offset`` keeps the advance for the lift."""
        mj, m, d = self._mj, self.model, self.data
        palm = m.geom("palm_box").id
        jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        zero = np.zeros(7)
        travel, n = 0.0, int(np.ceil(max_travel / (speed * self.dt)))
        if self.contacts()[2]:
            return 0.0, True
        touched = False
        for _ in range(n):
            u = d.xpos[self.object_body] - d.geom_xpos[palm]
            u[2] = max(u[2], 0.0)  # never down: that would only press the object into its support
            mj.mj_jacSite(m, d, jp, jr, self.hand_site)
            jac = np.vstack([jp[:, self.arm_v], jr[:, self.arm_v]])
            dq = np.linalg.lstsq(jac, np.concatenate([speed * u / np.linalg.norm(u), np.zeros(3)]), rcond=None)[0]
            self.arm_offset = self.arm_offset + dq * self.dt
            travel += speed * self.dt
            q_ref, dq_ref = command.update(self.dt, d.qpos[self.hand_q], *self.finger_forces())
            self.step(qa_hold + self.arm_offset, dq, zero, q_ref, dq_ref, "envelop")
            touched = self.contacts()[2]
            if touched:
                break
        self.grasp(np.broadcast_to(qa_hold, (settle_steps, 7)), np.zeros((settle_steps, 7)),
                   np.zeros((settle_steps, 7)), command, "envelop")
        return travel, bool(touched)
