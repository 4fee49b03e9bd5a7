"""The synergies file (``"format": "synergrasp.synergies/1"``): what the database hands synthesis.

Eigengrasps are unit vectors in the hand's joint space (variance order); amplitudes are in
radians along them; ``wrist_rpy_start`` is the mean wrist orientation of the source grasps in
their task frames (the paper's Table II).

``explained_variance_ratio`` is null where the source gives no variance (a published set's
columns, an all-zero EigenValue list), with ``explained_variance_note`` saying why;
``self_collision_fraction`` is the share of the first two amplitudes' box where the hand collides
with itself (synergrasp/robot_hand/free_region.py), null when not computed. Readers accept files without them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from synergrasp.atomic import read_json, write_json
from synergrasp.errors import FormatError

FORMAT = "synergrasp.synergies/1"
ROBOT_HAND = "dlr_hit_hand_ii"
HUMAN_HAND = "human_17"


@dataclass
class Synergies:
    """A synergy set: mean posture (J,), eigengrasps (K, J) unit rows, limits (K, 2) rad."""

    hand: str
    joint_names: list[str]
    mean: np.ndarray
    eigengrasps: np.ndarray
    explained_variance_ratio: np.ndarray | None
    amplitude_limits: np.ndarray
    wrist_rpy_start: np.ndarray
    source: dict = field(default_factory=dict)
    explained_variance_note: str | None = None
    self_collision_fraction: float | None = None

    def __post_init__(self) -> None:
        self.mean = np.asarray(self.mean, dtype=float)
        self.eigengrasps = np.atleast_2d(np.asarray(self.eigengrasps, dtype=float))
        if self.explained_variance_ratio is not None:
            self.explained_variance_ratio = np.asarray(self.explained_variance_ratio, dtype=float)
        if self.self_collision_fraction is not None:
            self.self_collision_fraction = float(self.self_collision_fraction)
        self.amplitude_limits = np.atleast_2d(np.asarray(self.amplitude_limits, dtype=float))
        self.wrist_rpy_start = np.asarray(self.wrist_rpy_start, dtype=float)
        self.validate()

    @property
    def n_components(self) -> int:
        return self.eigengrasps.shape[0]

    def validate(self) -> None:
        j = len(self.joint_names)
        k = self.eigengrasps.shape[0]
        checks = [
            (self.mean.shape == (j,), f"mean has shape {self.mean.shape}, expected ({j},)"),
            (self.eigengrasps.shape == (k, j), f"eigengrasps have shape {self.eigengrasps.shape}, expected (K, {j})"),
            (self.explained_variance_ratio is None or self.explained_variance_ratio.shape == (k,),
             "explained_variance_ratio must have one value per eigengrasp (or be null)"),
            (self.self_collision_fraction is None or 0.0 <= self.self_collision_fraction <= 1.0,
             "self_collision_fraction must lie in [0, 1]"),
            (self.amplitude_limits.shape == (k, 2), "amplitude_limits must be [[lo, hi], ...] per eigengrasp"),
            (self.wrist_rpy_start.shape == (3,), "wrist_rpy_start must be [roll, pitch, yaw]"),
        ]
        for ok, message in checks:
            if not ok:
                raise FormatError(f"synergies: {message}")
        arrays = [self.mean, self.eigengrasps, self.amplitude_limits, self.wrist_rpy_start]
        arrays += [] if self.explained_variance_ratio is None else [self.explained_variance_ratio]
        if not all(np.all(np.isfinite(a)) for a in arrays):
            raise FormatError("synergies: non-finite numbers")
        norms = np.linalg.norm(self.eigengrasps, axis=1)
        if np.any(np.abs(norms - 1.0) > 1e-6):
            raise FormatError(f"synergies: eigengrasps must be unit vectors (norms {np.round(norms, 6).tolist()})")
        if np.any(self.amplitude_limits[:, 0] > self.amplitude_limits[:, 1]):
            raise FormatError("synergies: an amplitude limit has lower > upper")

    def posture(self, amplitudes: np.ndarray) -> np.ndarray:
        """Joint postures p = mean + Σ a_i e_i (eq. 4), unclamped. amplitudes (..., K) rad → (..., J) rad."""
        return self.mean + np.asarray(amplitudes, dtype=float) @ self.eigengrasps

    def to_dict(self) -> dict:
        extra = {} if self.explained_variance_note is None else {"explained_variance_note": self.explained_variance_note}
        if self.self_collision_fraction is not None:
            extra["self_collision_fraction"] = self.self_collision_fraction
        return {
            "format": FORMAT,
            "hand": self.hand,
            "joint_names": list(self.joint_names),
            "mean": self.mean.tolist(),
            "eigengrasps": self.eigengrasps.tolist(),
            "explained_variance_ratio": None if self.explained_variance_ratio is None else self.explained_variance_ratio.tolist(),
            **extra,
            "amplitude_limits": self.amplitude_limits.tolist(),
            "wrist_rpy_start": self.wrist_rpy_start.tolist(),
            "source": self.source,
        }

    @classmethod
    def from_dict(cls, data: dict) -> "Synergies":
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise FormatError(f"not a synergies file (expected \"format\": \"{FORMAT}\")")
        try:
            return cls(
                hand=str(data["hand"]),
                joint_names=[str(n) for n in data["joint_names"]],
                mean=data["mean"],
                eigengrasps=data["eigengrasps"],
                explained_variance_ratio=data["explained_variance_ratio"],
                amplitude_limits=data["amplitude_limits"],
                wrist_rpy_start=data["wrist_rpy_start"],
                source=data.get("source", {}),
                explained_variance_note=data.get("explained_variance_note"),
                self_collision_fraction=data.get("self_collision_fraction"),
            )
        except KeyError as exc:
            raise FormatError(f"synergies file lacks the field {exc.args[0]!r}") from None
        except (TypeError, ValueError) as exc:
            raise FormatError(f"synergies file has a malformed field: {exc}") from None

    def save(self, path: str | Path) -> None:
        write_json(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> "Synergies":
        return cls.from_dict(read_json(path))
