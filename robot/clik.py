"""Closed-loop kinematic inversion (CLIK) of the redundant LWR 4+ along a Cartesian path.

Per control step (Siciliano et al., *Robotics*, §3.7): the tool-frame error e = [p_d − p;  e_O] with the
quaternion orientation error e_O = η·ε_d − η_d·ε − ε_d × ε, and

    q̇ = J*(v_d + K e) + (I − J*J) q̇₀,    J* = Jᵀ(JJᵀ + λ²I)⁻¹ (damped least squares),

with λ raised smoothly when the smallest singular value of J falls below a threshold, and q̇₀ the
gradient of the distance from the joint-range centres (motion in the null space, away from the limits).
q is integrated by Euler at the path's rate. The whole loop is one numba kernel (``_kernels.clik_loop_nb``).

:func:`plan_joint_path` adds the checks that make a plan refusable before any motion: the pose is out
of the arm's reach, the inversion does not converge, a joint position or velocity limit is exceeded on
any sample, or the path passes near a singularity. Each raises :class:`RobotError` with the reason.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from synergrasp.checks import check_fields
from synergrasp.errors import RobotError
from synergrasp.robot._kernels import ClikGains, clik_loop_nb
from synergrasp.robot.arm import JOINT_NAMES, ArmModel, dh_arrays, load_arm
from synergrasp.robot.trajectory import CartesianPath


@dataclass(frozen=True)
class ClikSettings:
    """Gains and refusal thresholds of the inversion."""

    gain_position: float = 300.0           # 1/s; K·dt < 1 keeps the Euler loop stable at 1 kHz
    gain_orientation: float = 300.0        # 1/s
    damping: float = 1e-4                  # λ away from singularities (m-scale units)
    damping_max: float = 0.04              # λ at a singularity
    damping_sigma: float = 0.03            # σ_min below which λ ramps up
    nullspace_gain: float = 20.0           # 1/s on the joint-range-centring gradient
    settle_steps_max: int = 2000           # extra steps at the goal when the path ends unconverged
    position_tolerance_m: float = 1e-6     # convergence at the goal (well inside 0.01 mm)
    orientation_tolerance_rad: float = 1e-5
    singular_sigma: float = 5e-3           # refuse a path on which σ_min(J) drops below this
    limit_margin_rad: float = 0.0          # refuse within this margin of a position limit
    velocity_fraction: float = 1.0         # refuse joint speeds above this fraction of the limits

    def __post_init__(self):
        check_fields(self, RobotError, positive=("gain_position", "gain_orientation", "damping", "damping_max", "damping_sigma", "position_tolerance_m",
                        "orientation_tolerance_rad", "singular_sigma", "velocity_fraction"),
              non_negative=("nullspace_gain", "limit_margin_rad"), at_least={"settle_steps_max": 1})


@dataclass
class JointPath:
    """The inversion's result, sampled at the path's rate (M ≥ N samples; the tail settles at the goal)."""

    t: np.ndarray              # (M,) s
    q: np.ndarray              # (M, 7) rad
    dq: np.ndarray             # (M, 7) rad/s
    sigma_min: np.ndarray      # (M,) smallest singular value of the tool Jacobian
    position_error: np.ndarray  # (M,) m, tool position error before each step
    orientation_error: np.ndarray  # (M,) rad, tool orientation error angle before each step

    @property
    def final_position_error(self) -> float:
        return float(self.position_error[-1])

    @property
    def final_orientation_error(self) -> float:
        return float(self.orientation_error[-1])


def _invert_path(q0: np.ndarray, path: CartesianPath, tool: np.ndarray, settings: ClikSettings | None = None,
                arm: ArmModel | None = None) -> JointPath:
    """Track ``path`` (poses of the tool frame in the base frame) from joints ``q0`` (7,) rad.

    tool: (4, 4) tool (hand) frame in the flange frame. The path must be uniformly sampled.
    """
    settings = settings or ClikSettings()
    arm = arm or load_arm()
    dt = float(path.t[1] - path.t[0])
    gains = ClikGains(kp=float(settings.gain_position), ko=float(settings.gain_orientation), lam0=float(settings.damping),
                      lam_max=float(settings.damping_max), lam_sigma=float(settings.damping_sigma),
                      k0=float(settings.nullspace_gain), centre=(arm.lower + arm.upper) / 2,
                      inv_range2=1.0 / (arm.upper - arm.lower) ** 2)
    q, dq, sig, ep, eo = clik_loop_nb(
        np.asarray(q0, dtype=float), np.ascontiguousarray(path.position), np.ascontiguousarray(path.quaternion),
        np.ascontiguousarray(path.velocity), np.ascontiguousarray(path.angular_velocity), dt, dh_arrays(arm),
        np.ascontiguousarray(tool, dtype=float), gains, int(settings.settle_steps_max),
        settings.position_tolerance_m, settings.orientation_tolerance_rad,
    )
    t = path.t[0] + dt * np.arange(len(q))
    return JointPath(t=t, q=q, dq=dq, sigma_min=sig, position_error=ep, orientation_error=eo)


def _check_reach(goal_tool: np.ndarray, tool: np.ndarray, arm: ArmModel | None = None) -> None:
    """Refuse a goal (4, 4) tool pose in the base frame whose wrist centre the arm cannot reach.

    The LWR's wrist centre (A5/A6 axes) lies ``d7`` behind the flange; its distance from the shoulder
    must lie between the elbow-limited minimum and the straight-arm maximum.
    """
    arm = arm or load_arm()
    flange = goal_tool @ np.linalg.inv(tool)
    wrist = flange[:3, 3] - arm.flange_offset * flange[:3, 2]
    dist = float(np.linalg.norm(wrist - np.array([0.0, 0.0, arm.shoulder_height])))
    upper_arm, forearm = float(arm.d[2]), float(arm.d[4])
    elbow_limit = float(arm.upper[3])
    d_min = np.sqrt(upper_arm**2 + forearm**2 + 2 * upper_arm * forearm * np.cos(elbow_limit))
    if dist > arm.reach - 1e-3:
        raise RobotError(
            f"unreachable pose: the wrist centre is {dist:.3f} m from the shoulder, the arm reaches {arm.reach:.3f} m"
        )
    if dist < d_min + 1e-3:
        raise RobotError(
            f"unreachable pose: the wrist centre is {dist:.3f} m from the shoulder, closer than the elbow limit allows "
            f"({d_min:.3f} m)"
        )


def _check_joint_path(path: JointPath, settings: ClikSettings | None = None, arm: ArmModel | None = None,
                      what: str = "path") -> None:
    """Refuse a joint path that leaves the position limits, exceeds a velocity limit or nears a singularity."""
    settings = settings or ClikSettings()
    arm = arm or load_arm()
    lo, hi = arm.lower + settings.limit_margin_rad, arm.upper - settings.limit_margin_rad
    bad = (path.q < lo) | (path.q > hi)
    if bad.any():
        k, j = np.argwhere(bad)[0]
        raise RobotError(
            f"{what} violates the position limit of {JOINT_NAMES[j]} at t = {path.t[k]:.3f} s "
            f"({np.degrees(path.q[k, j]):.1f}° outside ±{np.degrees(hi[j]):.1f}°)"
        )
    vmax = arm.velocity_limit * settings.velocity_fraction
    speed = np.abs(path.dq)
    if (speed > vmax).any():
        k, j = np.argwhere(speed > vmax)[0]
        raise RobotError(
            f"{what} violates the velocity limit of {JOINT_NAMES[j]} at t = {path.t[k]:.3f} s "
            f"({speed[k, j]:.2f} rad/s > {vmax[j]:.2f} rad/s)"
        )
    low = path.sigma_min < settings.singular_sigma
    if low.any():
        k = int(np.argmax(low))
        raise RobotError(
            f"{what} passes near a singularity at t = {path.t[k]:.3f} s "
            f"(smallest singular value of the Jacobian {path.sigma_min[k]:.2e} < {settings.singular_sigma:.0e})"
        )


def plan_joint_path(q0: np.ndarray, path: CartesianPath, tool: np.ndarray, settings: ClikSettings | None = None,
                    arm: ArmModel | None = None, what: str = "reach") -> JointPath:
    """Invert ``path`` and refuse it (RobotError) if it is unreachable, leaves a limit or nears a singularity."""
    settings = settings or ClikSettings()
    arm = arm or load_arm()
    goal = np.eye(4)
    goal[:3, :3] = Rotation.from_quat(path.quaternion[-1]).as_matrix()
    goal[:3, 3] = path.position[-1]
    _check_reach(goal, tool, arm)
    result = _invert_path(q0, path, tool, settings, arm)
    _check_joint_path(result, settings, arm, what)
    if (result.final_position_error > settings.position_tolerance_m
            or result.final_orientation_error > settings.orientation_tolerance_rad):
        raise RobotError(
            f"unreachable pose: the {what} ends {result.final_position_error * 1e3:.3f} mm and "
            f"{np.degrees(result.final_orientation_error):.4f}° from the goal"
        )
    return result
