"""Joint-space control of the DLR/HIT Hand II: PD torques, and a contact-aware closing command.

The PD law per joint (15 actuated joints, JOINT_NAMES order):

    τ = Kp (q_ref − q) + Kd (q̇_ref − q̇) + τ_ff,   clipped to the datasheet torques,

with τ_ff the gravity/bias torque of the links (the distal joint's share is carried by its PIP, to
which it is coupled 1:1); references stay inside the software joint limits (position-limited PD).

The closing command starts from the opened preshape the hand approached with and drives the
flexion references, all fingers together on one time scale, first back to the plan's preshape
(every joint arrives there at the same instant, so the fingers reach the object together, as the
planner closed them) and then on towards the flexion limits at ``closing_speed``. It is
contact-aware. First a joint whose links touch (``touch_force_n``) waits there until every finger
has touched, reached its limit or stalled (or half the closing time has passed), so a finger that
arrives early does not push a light object off its support before the others hold it; then all
squeeze together, and a joint stops pushing once its links press with the grip force
(:func:`grip_force`) on anything (the MCP by the whole finger's contact force, the PIP by the medial and distal
links' force, so a finger whose proximal link touches first still wraps with its distal links);
its reference then holds, so the finger keeps pressing with about that force however the object
yields. A joint whose force falls below ``release_fraction`` of the grip force (the object slipped
or settled) advances again. The references are position-limited too: one never leads its joint by
more than ``max_lead``, so a finger blocked by anything (the stand, the table, the object before
the force builds up) presses with at most ≈ Kp·max_lead instead of its saturated torque. The
command keeps running while the arm lifts and holds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from synergrasp.checks import check_fields
from synergrasp.errors import RobotError
from synergrasp.hardware import HandDatasheet, load_hand
from synergrasp.robot._kernels import closing_command_nb
from synergrasp.robot.hand import FINGERS, JOINT_NAMES


@dataclass(frozen=True)
class HandControlSettings:
    """Gains per joint kind (abd, mcp, pip), the preshape's opening, closing speed and grip force."""

    kp: tuple[float, float, float] = (6.0, 4.0, 2.0)        # N·m/rad
    kd: tuple[float, float, float] = (0.25, 0.15, 0.08)     # N·m·s/rad
    preshape_duration_s: float = 2.0
    opening: tuple[float, ...] = (0.5, 0.25, 0.0)          # flexion scales of the approach posture, tried in turn
    closing_speed: float = 0.5                             # rad/s of the references beyond the preshape
    grip_force_n: float | None = None                      # N per joint's links: stop pushing there (None: below)
    grip_safety: float = 2.0                               # grip force = max(min, safety · m g / μ)
    grip_force_min_n: float = 2.0
    touch_force_n: float = 0.2                             # N: a joint whose links feel this waits for the others
    max_lead: tuple[float, float, float] = (0.0, 0.25, 0.25)  # rad the reference may lead the joint
    release_fraction: float = 0.5                          # resume below this fraction of the grip force
    closing_duration_s: float = 3.0                        # the closing phase

    def __post_init__(self):
        check_fields(self, RobotError, positive=("preshape_duration_s", "closing_speed", "grip_force_n", "grip_safety", "touch_force_n",
                        "closing_duration_s"),
              non_negative=("kp", "kd", "opening", "grip_force_min_n", "max_lead"), fractions=("release_fraction",))


def grip_force(settings: HandControlSettings, object_mass_kg: float, friction: float) -> float:
    """N: the force at which a closing joint stops pushing. Unless set, each finger presses with
    ``grip_safety`` times the force that would carry the object's weight on friction alone, and at
    least ``grip_force_min_n`` (a light object is not squeezed harder than it needs)."""
    if settings.grip_force_n is not None:
        return float(settings.grip_force_n)
    return max(settings.grip_force_min_n, settings.grip_safety * object_mass_kg * 9.81 / friction)


def _per_joint(values: tuple[float, float, float]) -> np.ndarray:
    return np.tile(np.asarray(values, dtype=float), len(FINGERS))


def pd_torque(q: np.ndarray, dq: np.ndarray, q_ref: np.ndarray, dq_ref: np.ndarray, kp: np.ndarray, kd: np.ndarray,
              effort: np.ndarray, feedforward: np.ndarray | None = None) -> np.ndarray:
    """Joint torques (15,) N·m of the PD law, clipped to ±effort. All inputs (15,)."""
    tau = kp * (q_ref - q) + kd * (dq_ref - dq)
    if feedforward is not None:
        tau = tau + feedforward
    return np.minimum(np.maximum(tau, -effort), effort)


def opened_preshape(preshape: np.ndarray, scale: float, hand: HandDatasheet | None = None) -> np.ndarray:
    """(15,) rad: the preshape with every flexion scaled towards its open limit,
    lower + scale·(preshape − lower); abductions as planned. scale 1 is the preshape, 0 a flat hand."""
    hand = hand or load_hand()
    flex = np.array([n.split("_")[1] != "abd" for n in JOINT_NAMES])
    pre = np.clip(np.asarray(preshape, dtype=float), hand.lower, hand.upper)
    return np.where(flex, hand.lower + scale * (pre - hand.lower), pre)


class ClosingCommand:
    """The references of the closing phase, advanced one control step at a time.

    q_start: (15,) rad, the opened preshape the hand is at; q_preshape: (15,) rad, the plan's preshape;
    grip_force_n: N, the force at which a joint stops pushing (see :func:`grip_force`).
    """

    def __init__(self, q_start: np.ndarray, q_preshape: np.ndarray, grip_force_n: float,
                 settings: HandControlSettings | None = None, hand: HandDatasheet | None = None):
        self.settings = s = settings or HandControlSettings()
        self.grip_force_n = float(grip_force_n)
        self.hand = hand or load_hand()
        self.start = np.clip(np.asarray(q_start, dtype=float), self.hand.lower, self.hand.upper)
        self.preshape = np.clip(np.asarray(q_preshape, dtype=float), self.hand.lower, self.hand.upper)
        self.flex = np.array([n.split("_")[1] != "abd" for n in JOINT_NAMES])
        travel = np.where(self.flex, self.preshape - self.start, 0.0)
        self.t_preshape = max(float(np.abs(travel).max()) / s.closing_speed, 1e-3)   # s, common to all joints
        self.rate = travel / self.t_preshape                                          # rad/s up to the preshape
        self.tau = np.zeros(len(JOINT_NAMES))        # each joint's own time along the closing path
        self.pressing = np.zeros(len(JOINT_NAMES), dtype=bool)
        self.all_touched = False
        self.max_lead = _per_joint(s.max_lead)
        self.contact_posture = np.full(len(JOINT_NAMES), np.nan)
        # the reference at time 0 of the closing path (``_kernels.closing_command_nb`` advances it)
        self.q_ref = np.clip(np.where(self.flex, self.start, self.preshape), self.hand.lower, self.hand.upper)

    def joint_forces(self, force_proximal: np.ndarray, force_distal: np.ndarray) -> np.ndarray:
        """(15,) N: the contact force each joint's links feel (abd: none, mcp: the finger's, pip: its
        medial and distal links')."""
        out = np.zeros(len(JOINT_NAMES))
        out[1::3] = force_proximal + force_distal
        out[2::3] = force_distal
        return out

    def update(self, dt: float, q: np.ndarray, force_proximal: np.ndarray, force_distal: np.ndarray):
        """Advance by dt (s) given the measured joints q (15,) and the contact normal forces (5,) N
        on each finger's proximal and medial/distal links (from the object or anything else they
        press on). Returns (q_ref, dq_ref) (15,) each."""
        q_ref, dq_ref = self.advance(dt, 1, q, force_proximal, force_distal)
        return q_ref[0], dq_ref[0]

    def advance(self, dt: float, steps: int, q: np.ndarray, force_proximal: np.ndarray, force_distal: np.ndarray):
        """``steps`` updates of dt (s) each with the same measurements (a controller that samples the
        joints and forces once per ``steps`` control steps): (q_ref, dq_ref), (steps, 15) each."""
        s = self.settings
        force = self.joint_forces(np.asarray(force_proximal), np.asarray(force_distal))
        q_ref = np.empty((steps, len(JOINT_NAMES)))
        dq_ref = np.empty((steps, len(JOINT_NAMES)))
        self.all_touched = closing_command_nb(
            float(dt), np.asarray(q, dtype=float), force, self.tau, self.pressing, self.contact_posture, self.q_ref,
            q_ref, dq_ref, self.flex, self.hand.lower, self.hand.upper, self.start, self.rate, self.preshape,
            self.t_preshape, s.closing_speed, self.grip_force_n, s.release_fraction, s.touch_force_n, self.max_lead,
            s.closing_duration_s, self.all_touched)
        return q_ref, dq_ref

    @property
    def fingers_in_contact(self) -> list[str]:
        """Fingers with a flexion joint whose links touched the object."""
        return [f for k, f in enumerate(FINGERS) if np.isfinite(self.contact_posture[3 * k + 1: 3 * k + 3]).any()]


def gains(settings: HandControlSettings | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(Kp, Kd) as (15,) arrays in JOINT_NAMES order."""
    settings = settings or HandControlSettings()
    return _per_joint(settings.kp), _per_joint(settings.kd)
