"""Joint-space control of the DLR/HIT Hand II: PD torques, and the closing command until contact.

The PD law per joint (15 actuated joints, JOINT_NAMES order):

    τ = Kp (q_ref − q) + Kd (q̇_ref − q̇) + τ_ff,   clipped to the datasheet torques,

with τ_ff the gravity/bias torque of the links (the distal joint's share is carried by its PIP, to
which it is coupled 1:1). The closing command drives each finger from its preshape towards its
flexion limits at a constant speed; a finger's MCP reference stops where its proximal link touches
the object, and both its MCP and PIP references stop where its medial or distal link does. Once
every finger has stopped (on the object or at its limit), the references of the joints that touched
ramp to a ``squeeze`` ahead of the measured joint angle, all together, so each presses with a steady
torque ≈ Kp·squeeze however the object yields (a bounded grasp force, as the real hand's impedance
control gives), instead of one early finger pushing the object away before the others arrive.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from synergrasp.robot.hand import FINGERS, JOINT_NAMES, HandData, load_hand


@dataclass
class HandControlSettings:
    """Gains per joint kind (abd, mcp, pip), closing speed and squeeze."""

    kp: tuple[float, float, float] = (6.0, 4.0, 2.0)        # N·m/rad
    kd: tuple[float, float, float] = (0.25, 0.15, 0.08)     # N·m·s/rad
    closing_speed: float = 0.6                             # rad/s of the references while closing
    squeeze: tuple[float, float, float] = (0.0, 0.22, 0.22)  # rad ahead of the joint once in contact
    squeeze_ramp_s: float = 0.3                            # s to build up the squeeze
    preshape_duration_s: float = 2.0
    closing_duration_s: float = 3.5                        # the closing phase (fingers stop on contact)


def _per_joint(values: tuple[float, float, float]) -> np.ndarray:
    return np.tile(np.asarray(values, dtype=float), len(FINGERS))


def pd_torque(q: np.ndarray, dq: np.ndarray, q_ref: np.ndarray, dq_ref: np.ndarray, kp: np.ndarray, kd: np.ndarray,
              effort: np.ndarray, feedforward: np.ndarray | None = None) -> np.ndarray:
    """Joint torques (15,) N·m of the PD law, clipped to ±effort. All inputs (15,)."""
    tau = kp * (q_ref - q) + kd * (dq_ref - dq)
    if feedforward is not None:
        tau = tau + feedforward
    return np.minimum(np.maximum(tau, -effort), effort)


class ClosingCommand:
    """The references of the closing phase, advanced one control step at a time.

    q_start: (15,) rad, the preshape; the abduction references stay there.
    """

    def __init__(self, q_start: np.ndarray, settings: HandControlSettings | None = None, hand: HandData | None = None):
        self.settings = settings or HandControlSettings()
        self.hand = hand or load_hand()
        self.q_ref = np.clip(np.asarray(q_start, dtype=float), self.hand.lower, self.hand.upper).copy()
        flex = np.array([s != "abd" for s in (n.split("_")[1] for n in JOINT_NAMES)])
        self.moving = flex.copy()
        self.squeeze = _per_joint(self.settings.squeeze)
        self.contact_posture = np.full(len(JOINT_NAMES), np.nan)
        self.squeeze_s = 0.0

    def update(self, dt: float, q: np.ndarray, touching_proximal: np.ndarray, touching_distal: np.ndarray):
        """Advance by dt (s) given the measured joints q (15,) and per-finger contact flags (5,) bool.

        Returns (q_ref, dq_ref) (15,) each.
        """
        for f in range(len(FINGERS)):
            mcp, pip = 3 * f + 1, 3 * f + 2
            stop = [mcp, pip] if touching_distal[f] else ([mcp] if touching_proximal[f] else [])
            for j in stop:
                if self.moving[j]:
                    self.moving[j] = False
                    self.contact_posture[j] = q[j]
                    self.q_ref[j] = q[j]
        speed = self.settings.closing_speed
        self.q_ref = np.where(self.moving, np.minimum(self.q_ref + speed * dt, self.hand.upper), self.q_ref)
        self.moving &= self.q_ref < self.hand.upper
        dq_ref = np.where(self.moving, speed, 0.0)
        if not self.moving.any():
            self.squeeze_s += dt
            ramp = min(self.squeeze_s / self.settings.squeeze_ramp_s, 1.0)
            touched = np.isfinite(self.contact_posture)
            target = np.minimum(q + ramp * self.squeeze, self.hand.upper)
            self.q_ref = np.where(touched, target, self.q_ref)
        return self.q_ref, dq_ref

    @property
    def fingers_in_contact(self) -> list[str]:
        """Fingers with at least one joint stopped by contact."""
        return [f for k, f in enumerate(FINGERS) if np.isfinite(self.contact_posture[3 * k + 1: 3 * k + 3]).any()]


def gains(settings: HandControlSettings | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(Kp, Kd) as (15,) arrays in JOINT_NAMES order."""
    settings = settings or HandControlSettings()
    return _per_joint(settings.kp), _per_joint(settings.kd)
