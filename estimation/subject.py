"""A subject's calibration as a file (``"format": "synergrasp.calibration/1"``), and what a
calibration could not see.

A lab calibrates each subject once: :class:`SubjectCalibration` keeps what belongs to the hand (its
model, :class:`~synergrasp.estimation.handmodel.HandGeometry`) and what the calibration had to
assume (:class:`Fallback`: each with the joints it makes uncertain and by how much), not what
belongs to one session (the camera pose, the table). ``synergrasp track --save-calibration FILE``
writes one, ``track --calibration FILE`` and ``ingest --calibration FILE`` reuse it: the session's
own opening posture then gives only the wrist's start pose and the task frame.

File (JSON)::

    {"format": "synergrasp.calibration/1", "markers": 21, "source": "<session name>",
     "geometry": {"mcp": [[x, y, z] × 4], "splay": [4], "lengths": [[3] × 4], "thumb_cmc": [3],
                  "thumb_splay": rad, "thumb_lengths": [3], "dip_ratio": [4]},   # m, rad, hand frame
     "fallbacks": [{"what": "...", "joints": ["index_pip_flex", ...], "uncertainty_deg": 11.3}, ...]}
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from synergrasp.errors import FormatError, TrackingError
from synergrasp.estimation.handmodel import N_MARKERS, HandGeometry

FORMAT = "synergrasp.calibration/1"


@dataclass(frozen=True)
class Fallback:
    """Something the calibration could not see and assumed: ``what`` (one line), the joints it
    makes uncertain (JOINT_NAMES; none when it is the task frame or the wrist) and by how much (deg,
    one standard deviation; None when it is not an angle)."""

    what: str
    joints: tuple[str, ...] = ()
    uncertainty_deg: float | None = None

    def describe(self) -> str:
        """``what`` with its consequence, one line."""
        if not self.joints:
            return self.what
        by = "" if self.uncertainty_deg is None else f" by about {self.uncertainty_deg:.0f}°"
        return f"{self.what}; uncertain{by}: {', '.join(self.joints)}"

    def to_dict(self) -> dict:
        return {"what": self.what, "joints": list(self.joints), "uncertainty_deg": self.uncertainty_deg}

    @classmethod
    def from_dict(cls, d: dict) -> "Fallback":
        u = d.get("uncertainty_deg")
        return cls(str(d["what"]), tuple(str(j) for j in d.get("joints", ())), None if u is None else float(u))


@dataclass(frozen=True)
class SubjectCalibration:
    """A subject's hand model and the fallbacks its calibration took (see the module docstring)."""

    geometry: HandGeometry
    fallbacks: tuple[Fallback, ...] = ()
    source: str = ""
    markers: int = N_MARKERS
    format: str = field(default=FORMAT)

    def to_dict(self) -> dict:
        g = self.geometry
        return {
            "format": self.format, "markers": self.markers, "source": self.source,
            "geometry": {
                "mcp": np.asarray(g.mcp, float).tolist(), "splay": np.asarray(g.splay, float).tolist(),
                "lengths": np.asarray(g.lengths, float).tolist(), "thumb_cmc": np.asarray(g.thumb_cmc, float).tolist(),
                "thumb_splay": float(g.thumb_splay), "thumb_lengths": np.asarray(g.thumb_lengths, float).tolist(),
                "dip_ratio": np.asarray(g.dip_ratio, float).tolist(),
            },
            "fallbacks": [f.to_dict() for f in self.fallbacks],
        }

    @classmethod
    def from_dict(cls, d: dict, name: str = "calibration") -> "SubjectCalibration":
        """Read a record; another format or marker count is a one-line error naming ``name``."""
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            got = d.get("format") if isinstance(d, dict) else type(d).__name__
            raise FormatError(f"{name}: not a {FORMAT} file (format {got!r})")
        if d.get("markers") != N_MARKERS:
            raise TrackingError(f"{name}: a calibration of {d.get('markers')} markers; this tracker's hand has {N_MARKERS}")
        try:
            g = d["geometry"]
            shapes = {"mcp": (4, 3), "splay": (4,), "lengths": (4, 3), "thumb_cmc": (3,), "thumb_lengths": (3,),
                      "dip_ratio": (4,)}
            arrays = {k: np.asarray(g[k], dtype=float) for k in shapes}
            bad = [k for k, s in shapes.items() if arrays[k].shape != s or not np.isfinite(arrays[k]).all()]
            if bad or not np.isfinite(float(g["thumb_splay"])):
                raise FormatError(f"{name}: geometry fields {bad or ['thumb_splay']} are not finite arrays of the right shape")
            geometry = HandGeometry(thumb_splay=float(g["thumb_splay"]), **arrays)
            fallbacks = tuple(Fallback.from_dict(f) for f in d.get("fallbacks", []))
        except (KeyError, TypeError, ValueError) as exc:
            raise FormatError(f"{name}: malformed {FORMAT} record ({exc})") from None
        return cls(geometry, fallbacks, str(d.get("source", "")), N_MARKERS)

    def save(self, path) -> None:
        from synergrasp.atomic import atomic_path

        with atomic_path(Path(path)) as tmp:
            Path(tmp).write_text(json.dumps(self.to_dict(), indent=1, allow_nan=False) + "\n")

    @classmethod
    def load(cls, path) -> "SubjectCalibration":
        path = Path(path)
        try:
            record = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise FormatError(f"{path}: not a readable {FORMAT} file ({exc})") from None
        return cls.from_dict(record, str(path))
