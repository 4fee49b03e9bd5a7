"""The ground truth of a synthetic session: ``<name>.truth.parquet`` beside its MCAP.

Columns (docs/formats.md): ``frame``, ``t``, ``wrist_x wrist_y wrist_z`` (m) and ``wrist_roll wrist_pitch
wrist_yaw`` (rad) of the hand frame in the camera frame, the 17 joints (rad), and per marker
``marker_NN_x/_y/_z`` (m, camera frame) and ``marker_NN_visible`` (not hidden in the colour image).
The Parquet schema metadata key ``synergrasp.truth`` holds a JSON record with what benchmarks need
besides: subject, object, grasp_type, trial (strings, as in the session's metadata), the hand scale,
``task_from_camera`` (the 4×4 camera → task transform, row-major), the object's centre in the task
frame, the intrinsics, the frame rate and the phase boundaries (s).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from synergrasp.atomic import atomic_path
from synergrasp.errors import FormatError
from synergrasp.estimation.handmodel import JOINT_NAMES, N_MARKERS, WRIST_NAMES

METADATA_KEY = b"synergrasp.truth"
MARKER_COLUMNS: list[str] = [f"marker_{m:02d}_{a}" for m in range(N_MARKERS) for a in ("x", "y", "z", "visible")]
COLUMNS: list[str] = ["frame", "t"] + WRIST_NAMES + JOINT_NAMES + MARKER_COLUMNS


def truth_path(mcap_path) -> Path:
    """``<name>.truth.parquet`` beside ``<name>.mcap``."""
    p = Path(mcap_path)
    return p.with_name(p.name[: -len(".mcap")] + ".truth.parquet" if p.name.endswith(".mcap") else p.name + ".truth.parquet")


def truth_table(t: np.ndarray, wrist: np.ndarray, joints: np.ndarray, markers: np.ndarray, visible: np.ndarray) -> pd.DataFrame:
    """The truth columns from arrays over N frames.

    t (N,) s; wrist (N, 6) camera frame (m, rad rpy); joints (N, 17) rad; markers (N, 21, 3) m
    camera frame; visible (N, 21) bool.
    """
    n = len(t)
    data: dict[str, np.ndarray] = {"frame": np.arange(n, dtype=np.int64), "t": np.asarray(t, float)}
    for i, name in enumerate(WRIST_NAMES):
        data[name] = wrist[:, i]
    for i, name in enumerate(JOINT_NAMES):
        data[name] = joints[:, i]
    for m in range(N_MARKERS):
        for a, axis in enumerate("xyz"):
            data[f"marker_{m:02d}_{axis}"] = markers[:, m, a]
        data[f"marker_{m:02d}_visible"] = visible[:, m].astype(bool)
    return pd.DataFrame(data, columns=COLUMNS)


def write_truth(path, table: pd.DataFrame, meta: dict) -> None:
    """Write the truth table with its metadata record, atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    arrow = pa.Table.from_pandas(table, preserve_index=False)
    schema_meta = dict(arrow.schema.metadata or {})
    schema_meta[METADATA_KEY] = json.dumps(meta, allow_nan=False).encode()
    arrow = arrow.replace_schema_metadata(schema_meta)
    with atomic_path(path) as tmp:
        pq.write_table(arrow, tmp)


@dataclass
class Truth:
    table: pd.DataFrame
    meta: dict

    @property
    def task_from_camera(self) -> np.ndarray:
        """(4, 4) camera → task transform."""
        return np.array(self.meta["task_from_camera"], dtype=float)

    def markers(self) -> tuple[np.ndarray, np.ndarray]:
        """(N, 21, 3) m camera frame and (N, 21) bool visibility."""
        xyz = self.table[[f"marker_{m:02d}_{a}" for m in range(N_MARKERS) for a in "xyz"]].to_numpy()
        vis = self.table[[f"marker_{m:02d}_visible" for m in range(N_MARKERS)]].to_numpy(bool)
        return xyz.reshape(-1, N_MARKERS, 3), vis

    def states(self) -> np.ndarray:
        """(N, 23) wrist (camera frame) + joints, the estimation state order."""
        return self.table[WRIST_NAMES + JOINT_NAMES].to_numpy(float)


def read_truth(path) -> Truth:
    """Read a truth Parquet; a file without the metadata record or the columns is a FormatError."""
    import pyarrow.parquet as pq

    try:
        arrow = pq.read_table(path)
    except (OSError, ValueError) as exc:
        raise FormatError(f"{path}: not a readable truth Parquet ({exc})") from None
    raw = (arrow.schema.metadata or {}).get(METADATA_KEY)
    missing = [c for c in COLUMNS if c not in arrow.column_names]
    if raw is None or missing:
        raise FormatError(f"{path}: not a synergrasp truth file (missing {'metadata' if raw is None else missing[:3]})")
    return Truth(arrow.to_pandas(), json.loads(raw))
