"""Glove recordings of real grasps (CyberGlove-style joint angles) into the grasp database.

West–Hogan reach-to-grasp layout (``X_R2G_SUBJECTbyOBJECT_raw.mat``): a subjects × objects cell
array, each cell n × 23 (rad, :data:`synergrasp.database.mapping.CYBERGLOVE_23` order) with the
repetitions concatenated, and the time stamps beside it (``t_R2G_SUBJECTbyOBJECT_raw.mat``, n × 1 s
per cell). A repetition starts where time steps backwards or jumps by more than ``gap_s``.
Its angles are flexion-negative (every finger's MCP/PIP/DIP, T_Rot, T_MCP and T_IP grow negative
as the hand closes: the fingers' MCP average −0.25 rad at the start of a reach and −1.2 at the
grasp), so the reader flips those into the layout's flexion-positive convention.

Grasp posture of one recording: the hand holds still once the reach has closed on the object.
Joint speed is measured over ``speed_window_s``; the final hold is the last run of samples slower
than ``hold_speed`` that lasts to the end of the recording; the grasp posture is the per-joint
median over the first ``hold_s`` of it (the end of the reach), and its stability the RMS joint
speed there (rad/s, as for recorded sessions). A recording still moving at its end gives the
median of its last ``hold_s``.

CSV layout (``--format csv``), one header row, comma separated, angles in rad:

- ``subject``, ``object``, ``trial`` (required), ``grasp_type`` (optional), ``t`` (optional, s);
- the joint angles: either our 17 joint names (``thumb_cmc_flex`` … ``little_pip_flex``) or the
  23 CyberGlove names ``T_Rot T_MCP T_IP T_ABD I_MCP I_PIP I_DIP I_ABD M_… R_… L_… PA W_Pitch W_Yaw``;
- optionally ``wrist_task_roll``, ``wrist_task_pitch``, ``wrist_task_yaw`` (rad, the grasp's wrist
  orientation in its task frame; all three or none).

Without ``t`` every row is one grasp posture. With ``t`` the rows of one (subject, object,
grasp_type, trial) form a recording whose grasp posture is extracted as above.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from synergrasp.checks import check_fields
from synergrasp.database.anatomy import checked, describe
from synergrasp.database.mapping import CYBERGLOVE_23, layout_to_human
from synergrasp.database.matfile import load_mat, only_variable
from synergrasp.database.retarget import map_human
from synergrasp.database.schema import ROBOT_COLUMNS, WRIST_TASK_COLUMNS
from synergrasp.database.store import GraspDatabase, utc_now
from synergrasp.errors import DatabaseError, FormatError
from synergrasp.estimation.handmodel import JOINT_NAMES

WEST_HOGAN_OBJECTS = ["scissors", "zip_tie", "screwdriver", "wire_harness_tied", "wire_harness_untied"]
#: West–Hogan columns whose sign is flipped to make flexion positive.
WEST_HOGAN_FLEXION = ["T_Rot", "T_MCP", "T_IP"] + [f"{f}_{j}" for f in "IMRL" for j in ("MCP", "PIP", "DIP")]
WEST_HOGAN_SIGNS = np.where(np.isin(CYBERGLOVE_23, WEST_HOGAN_FLEXION), -1.0, 1.0)
WRIST_RPY = ["wrist_task_roll", "wrist_task_pitch", "wrist_task_yaw"]
FORMATS = ("west-hogan", "csv")


@dataclass(frozen=True)
class GloveSettings:
    """Repetition splitting and grasp-posture extraction (s, rad/s)."""

    gap_s: float = 1.0
    speed_window_s: float = 0.2
    hold_speed: float = 0.3
    hold_s: float = 0.5

    def __post_init__(self):
        check_fields(self, DatabaseError, positive=("gap_s", "speed_window_s", "hold_speed", "hold_s"))


@dataclass
class GloveGrasp:
    """One extracted grasp: human (17,) rad with NaN where unmeasured, wrist_rpy (3,) or None."""

    subject: str
    object: str
    grasp_type: str | None
    trial: str
    human: np.ndarray
    stability: float
    sample_start: int
    sample_end: int
    wrist_rpy: np.ndarray | None = None


def _split_repetitions(t: np.ndarray, gap_s: float) -> list[tuple[int, int]]:
    """Sample ranges [start, stop) of the repetitions in concatenated time stamps t (n,) s."""
    t = np.asarray(t, dtype=float).reshape(-1)
    dt = np.diff(t)
    breaks = np.flatnonzero((dt < 0.0) | (dt > gap_s)) + 1
    edges = np.r_[0, breaks, len(t)]
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b > a]


def _grasp_posture(t: np.ndarray, x: np.ndarray, settings: GloveSettings) -> tuple[np.ndarray, float, int, int]:
    """(posture (m,), stability rad/s, start, stop) of one recording: t (n,) s, x (n, m) rad."""
    t = np.asarray(t, dtype=float).reshape(-1)
    x = np.asarray(x, dtype=float)
    n = len(t)
    if n < 2:
        return x[-1].copy(), 0.0, max(n - 1, 0), n
    # Speed over a window rather than per sample: glove streams repeat samples.
    ahead = np.minimum(np.searchsorted(t, t + settings.speed_window_s), n - 1)
    span = np.maximum(t[ahead] - t, 1e-9)
    velocity = (x[ahead] - x) / span[:, None]
    still = np.linalg.norm(velocity, axis=1) < settings.hold_speed
    moving = np.flatnonzero(~still)
    if still[-1]:
        start = int(moving[-1] + 1) if len(moving) else 0
        stop = int(np.searchsorted(t, t[start] + settings.hold_s, side="right"))
    else:
        start = int(np.searchsorted(t, t[-1] - settings.hold_s))
        stop = n
    stop = max(stop, start + 1)
    window = slice(start, stop)
    stability = float(np.sqrt(np.mean(velocity[window] ** 2)))
    return np.median(x[window], axis=0), stability, start, stop


def _cells(path: Path, names: tuple[str, ...]) -> np.ndarray:
    cells = only_variable(path, load_mat(path), names)
    if cells.dtype != object or cells.ndim != 2:
        raise FormatError(f"{path}: expected a subjects × objects cell array, got {cells.dtype} {cells.shape}")
    return cells


#: The raw reach-to-grasp file of the West–Hogan data set, taken when a folder is given.
WEST_HOGAN_RAW = "X_R2G_SUBJECTbyOBJECT_raw.mat"


def _west_hogan_files(path: str | Path, times: str | Path | None = None) -> tuple[Path, Path]:
    """(angles file, time stamps file) of a West–Hogan import: ``path`` is the raw angles file or the
    data set's folder (its ``X_R2G_SUBJECTbyOBJECT_raw.mat``); the time stamps are ``times`` or the
    ``t_...`` file beside the angles."""
    path = Path(path)
    if path.is_dir():
        path = path / WEST_HOGAN_RAW
        if not path.is_file():
            raise FormatError(f"{path.parent}: no {WEST_HOGAN_RAW} in this folder (give the raw angles file)")
    if times is None:
        times = path.with_name("t_" + path.name[2:] if path.name.startswith("X_") else "t_" + path.name)
        if not times.is_file():
            raise FormatError(f"{path}: the time stamps file {times.name} is not beside it (give it with --times)")
    return path, Path(times)


def read_west_hogan(x_path: str | Path, t_path: str | Path | None = None, settings: GloveSettings | None = None) -> list[GloveGrasp]:
    """Every repetition's grasp from the West–Hogan raw reach-to-grasp files."""
    settings = settings or GloveSettings()
    x_path, t_path = _west_hogan_files(x_path, t_path)
    xs = _cells(x_path, ("X_R2G_SUBJECTbyOBJECT",))
    ts = _cells(t_path, ("t_R2G_SUBJECTbyOBJECT",))
    if xs.shape != ts.shape:
        raise FormatError(f"{x_path} holds {xs.shape} cells but {t_path} {ts.shape}")
    grasps = []
    for (s, o), x in np.ndenumerate(xs):
        x = np.asarray(x, dtype=float)
        t = np.asarray(ts[s, o], dtype=float).reshape(-1)
        if x.ndim != 2 or x.shape[1] != 23 or len(t) != len(x):
            raise FormatError(f"{x_path}: cell ({s + 1}, {o + 1}) is {x.shape} with {len(t)} time stamps, expected n × 23")
        if not np.all(np.isfinite(x)):
            raise FormatError(f"{x_path}: cell ({s + 1}, {o + 1}) holds non-finite angles (NaN or inf)")
        x = x * WEST_HOGAN_SIGNS
        obj = WEST_HOGAN_OBJECTS[o] if o < len(WEST_HOGAN_OBJECTS) else f"object_{o + 1}"
        for rep, (a, b) in enumerate(_split_repetitions(t, settings.gap_s), start=1):
            posture, stability, i0, i1 = _grasp_posture(t[a:b], x[a:b], settings)
            grasps.append(GloveGrasp(
                subject=f"west-hogan-{s + 1}", object=obj, grasp_type=None, trial=str(rep),
                human=layout_to_human(posture, "cyberglove_23"), stability=stability,
                sample_start=a + i0, sample_end=a + i1 - 1,
            ))
    return grasps


def read_glove_csv(path: str | Path, settings: GloveSettings | None = None) -> list[GloveGrasp]:
    """Grasps from a CSV of the documented layout (module docstring)."""
    settings = settings or GloveSettings()
    path = Path(path)
    try:
        table = pd.read_csv(path)
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise FormatError(f"{path}: not a readable CSV ({exc})") from None
    missing = [c for c in ("subject", "object", "trial") if c not in table.columns]
    if missing:
        raise FormatError(f"{path}: the CSV lacks the columns {', '.join(missing)}")
    if all(c in table.columns for c in JOINT_NAMES):
        layout, joints = None, JOINT_NAMES
    elif all(c in table.columns for c in CYBERGLOVE_23):
        layout, joints = "cyberglove_23", CYBERGLOVE_23
    else:
        raise FormatError(f"{path}: the CSV has neither our 17 joint columns nor the 23 CyberGlove columns")
    present = [c for c in WRIST_RPY if c in table.columns]
    if present and len(present) != 3:
        raise FormatError(f"{path}: give all of {', '.join(WRIST_RPY)} or none")
    try:
        values = table[joints].to_numpy(dtype=float)
        wrist = table[WRIST_RPY].to_numpy(dtype=float) if present else None
        t = table["t"].to_numpy(dtype=float) if "t" in table.columns else None
    except ValueError as exc:
        raise FormatError(f"{path}: a joint, wrist or t value is not a number ({exc})") from None
    bad = ~np.all(np.isfinite(values), axis=1)
    if bad.any():
        raise FormatError(f"{path}: {int(bad.sum())} rows hold a missing or non-finite joint angle (first: data row "
                          f"{int(np.flatnonzero(bad)[0]) + 1}); nothing imported")
    if "grasp_type" not in table.columns:
        table["grasp_type"] = None
    key_columns = ["subject", "object", "grasp_type", "trial"]
    keys = table[key_columns].astype(object).where(table[key_columns].notna(), None)
    groups = [[i] for i in range(len(table))] if t is None else list(
        keys.astype(str).groupby(list(keys.columns), sort=False, dropna=False).indices.values()
    )
    grasps = []
    for rows in groups:
        rows = np.sort(np.asarray(rows))
        if t is None:
            posture, stability, i0, i1 = values[rows[0]], 0.0, 0, 1
        else:
            posture, stability, i0, i1 = _grasp_posture(t[rows], values[rows], settings)
        first = keys.iloc[rows[0]]
        human = posture if layout is None else layout_to_human(posture, layout)
        rpy = None if wrist is None else np.median(wrist[rows][i0:i1], axis=0)
        grasps.append(GloveGrasp(
            subject=str(first["subject"]), object=str(first["object"]),
            grasp_type=None if first["grasp_type"] is None else str(first["grasp_type"]), trial=str(first["trial"]),
            human=np.asarray(human, dtype=float), stability=stability,
            sample_start=int(rows[i0]), sample_end=int(rows[i1 - 1]), wrist_rpy=rpy,
        ))
    if not grasps:
        raise FormatError(f"{path}: no grasp rows")
    return grasps


def import_glove(
    db: GraspDatabase, path: str | Path, fmt: str, times: str | Path | None = None, settings: GloveSettings | None = None,
    mapping: str = "kinematic", clip: bool = False,
) -> dict:
    """Import a glove file's grasps in one transaction; re-importing the same file is skipped.

    Angles outside the anatomical limits are counted per joint (the result's ``out_of_limits`` and
    ``warning``, and the import record) and, with ``clip``, clipped before they are stored and
    mapped; the robot columns come from ``mapping`` (retarget.py: kinematic, with the default hand,
    or joint by joint).
    """
    path = Path(path)
    if fmt == "west-hogan":
        path, times = _west_hogan_files(path, times)
        grasps = read_west_hogan(path, times, settings)
        files = [path, times]
    elif fmt == "csv":
        grasps = read_glove_csv(path, settings)
        files = [path]
    else:
        raise FormatError(f"unknown glove format {fmt!r}; use {' or '.join(FORMATS)}")
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    human, counts = checked(np.array([g.human for g in grasps]), clip)
    warning = describe(counts, len(grasps), clip) if counts else None
    with db.transaction() as cur:
        existing = db.find_import(cur, "glove", fmt, digest)
        if existing is not None:
            return {"import_id": existing, "grasps": 0, "skipped": True, "out_of_limits": counts, "warning": warning}
        robot = map_human(human, mapping)
        import_id = db.add_import(cur, "glove", fmt, str(path), digest,
                                  {"files": [str(f) for f in files if f], "grasps": len(grasps), "mapping": mapping,
                                   "out_of_limits": counts, "clipped": bool(clip)})
        now = utc_now()
        for g, h, r in zip(grasps, human, robot):
            row = {
                "source": fmt, "import_id": import_id,
                "subject_id": db.ensure(cur, "subjects", g.subject),
                "object_id": db.ensure(cur, "objects", g.object, kind=None, description={"source": fmt}),
                "grasp_type_id": db.ensure(cur, "grasp_types", g.grasp_type),
                "trial": g.trial, "frame_start": g.sample_start, "frame_end": g.sample_end,
                **{n: (None if np.isnan(v) else float(v)) for n, v in zip(JOINT_NAMES, h)},
                **dict(zip(ROBOT_COLUMNS, r.tolist())),
                "stability": g.stability, "created_at": now,
            }
            if g.wrist_rpy is not None:
                row.update(zip(WRIST_TASK_COLUMNS[3:], map(float, g.wrist_rpy)))
            db.insert(cur, "grasps", row)
    return {"import_id": import_id, "grasps": len(grasps), "skipped": False, "mapping": mapping, "out_of_limits": counts,
            "warning": warning}
