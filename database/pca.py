"""Postural synergies: PCA (scikit-learn) over selected grasps, in robot (15) or human (17) joint space.

Eigengrasps are the principal axes (unit vectors, variance order); each is signed so that a
positive amplitude closes the hand on average (its joint values sum to ≥ 0). Amplitude limits
come from the spread of the grasps' own amplitudes (their range, widened by a margin), or the
paper's ±2 rad when there are too few grasps to trust a spread. The starting wrist orientation is
the rotation mean of the grasps' task-frame wrist orientations (the paper's Table II).

In human space, joints a source does not measure (NULL, e.g. a glove's thumb MCP abduction) are
held at the calibration posture (0), so they carry no variance.

Robot space (``mapping``): each grasp's robot columns are used as stored when they were made by
the mapping asked for (the session's metadata or the import's record says which; older rows are
``joint``); otherwise they are re-mapped from the human columns (retarget.py; a session's subject by
its recorded hand length, glove data by the default hand).

Validation: k components need at least k + 1 grasps whose postures span k directions (a 2-grasp
selection gives one synergy, not two); a selection that does not is an error naming what it has.
Fewer than ``min_grasps_for_limits`` grasps is a warning (the limits fall back to the paper's ±2).
A robot set also gets its ``self_collision_fraction`` (synergrasp/robot_hand/free_region.py), with a warning
naming the parts when it exceeds a half.
"""

from __future__ import annotations

import contextlib
import json
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import numpy as np
import pandas as pd

from synergrasp.atomic import atomic_path
from synergrasp.checks import check_fields
from synergrasp.database.mapping import ROBOT_JOINT_NAMES
from synergrasp.database.schema import ROBOT_COLUMNS
from synergrasp.database.store import GraspDatabase, utc_now
from synergrasp.errors import DatabaseError
from synergrasp.estimation.handmodel import JOINT_NAMES
from synergrasp.rotations import mean_rpy
from synergrasp.synergies import HUMAN_HAND, ROBOT_HAND, Synergies

SPACES = {
    "robot": (ROBOT_HAND, ROBOT_JOINT_NAMES, ROBOT_COLUMNS),
    "human": (HUMAN_HAND, JOINT_NAMES, JOINT_NAMES),
}
WRIST_RPY_COLUMNS = ["wrist_task_roll", "wrist_task_pitch", "wrist_task_yaw"]


@dataclass(frozen=True)
class SynergySettings:
    """n_components eigengrasps in ``space``; limits widen the amplitudes' range by ``limit_margin``
    of it, or are ±default_limit (rad, the paper's) with fewer than ``min_grasps_for_limits`` grasps."""

    n_components: int = 2
    space: Literal["robot", "human"] = "robot"
    mapping: Literal["kinematic", "joint"] = "kinematic"
    default_limit: float = 2.0
    min_grasps_for_limits: int = 10
    limit_margin: float = 0.1

    def __post_init__(self):
        check_fields(self, DatabaseError, positive=("default_limit",), non_negative=("limit_margin",), at_least={"n_components": 1, "min_grasps_for_limits": 1})


@dataclass
class SynergyFit:
    synergies: Synergies
    explained_variance_ratio_all: np.ndarray  # (min(N, J),) for the scree plot
    amplitudes: np.ndarray  # (N, K) rad, the grasps' own amplitudes
    warnings: list[str] = field(default_factory=list)

#: Components whose variance is below this share of the total are no direction of the data (rank deficiency).
RANK_TOLERANCE = 1e-9


def fit_synergies(
    postures: np.ndarray,
    joint_names: list[str],
    hand: str,
    wrist_rpy: np.ndarray | None = None,
    settings: SynergySettings | None = None,
    source: dict | None = None,
) -> SynergyFit:
    """PCA of postures (N, J) rad; wrist_rpy (M, 3) rad task-frame orientations (M may be 0)."""
    from sklearn.decomposition import PCA

    settings = settings or SynergySettings()
    x = np.asarray(postures, dtype=float)
    n, j = x.shape
    k = settings.n_components
    if n < 2:
        raise DatabaseError(f"need at least 2 grasps for synergies, the selection has {n}")
    if not 1 <= k <= min(n - 1, j):
        raise DatabaseError(f"cannot extract {k} synergies from {n} grasps of {j} joints: {n} grasps span at most "
                            f"{min(n - 1, j)} directions (need ≥ {k + 1} grasps, or ask for fewer with -n)")
    if not np.all(np.isfinite(x)):
        raise DatabaseError("the selected postures contain non-finite values")
    if np.allclose(x.var(axis=0).sum(), 0.0):
        raise DatabaseError(f"the {n} selected grasps are identical: no variance to extract synergies from")
    pca = PCA().fit(x)
    rank = int(np.sum(pca.explained_variance_ratio_ > RANK_TOLERANCE))
    if rank < k:
        raise DatabaseError(f"the {n} selected grasps span only {rank} direction(s) of joint space: {k} synergies would "
                            f"be arbitrary (rank-deficient; ask for -n {rank} or select more varied grasps)")
    notes = []
    if n < settings.min_grasps_for_limits:
        notes.append(f"only {n} grasps for {k} synergies: amplitude limits are the default ±{settings.default_limit:g} rad, "
                     f"not the grasps' spread (≥ {settings.min_grasps_for_limits} grasps give that)")
    components = pca.components_[:k].copy()
    signs = np.where(components.sum(axis=1) < 0.0, -1.0, 1.0)
    components *= signs[:, None]
    components /= np.linalg.norm(components, axis=1, keepdims=True)
    mean = pca.mean_
    amplitudes = (x - mean) @ components.T
    if n >= settings.min_grasps_for_limits:
        lo, hi = amplitudes.min(axis=0), amplitudes.max(axis=0)
        pad = settings.limit_margin * (hi - lo)
        limits = np.stack([lo - pad, hi + pad], axis=1)
    else:
        limits = np.tile([-settings.default_limit, settings.default_limit], (k, 1))
    rpy = np.zeros(3) if wrist_rpy is None or len(wrist_rpy) == 0 else mean_rpy(np.asarray(wrist_rpy))
    synergies = Synergies(
        hand=hand,
        joint_names=list(joint_names),
        mean=mean,
        eigengrasps=components,
        explained_variance_ratio=pca.explained_variance_ratio_[:k],
        amplitude_limits=limits,
        wrist_rpy_start=rpy,
        source=dict(source or {}),
    )
    if hand == ROBOT_HAND:
        synergies, more = with_self_collision(synergies)
        notes += more
    return SynergyFit(synergies, pca.explained_variance_ratio_.copy(), amplitudes, notes)


def with_self_collision(synergies: Synergies) -> tuple[Synergies, list[str]]:
    """(the set with its self-collision fraction (synergrasp/robot_hand/free_region.py), the warning when that exceeds a half)."""
    from synergrasp.robot_hand.free_region import WARN_FRACTION, map_free_region

    region = map_free_region(synergies)
    synergies = replace(synergies, self_collision_fraction=region.fraction)
    if region.fraction <= WARN_FRACTION:
        return synergies, []
    return synergies, [f"the hand collides with itself in {100 * region.fraction:.0f} % of the set's amplitude box "
            f"({region.describe()} of it); synthesis starts only from the rest"]


def select_postures(grasps: pd.DataFrame, space: str) -> tuple[np.ndarray, np.ndarray]:
    """(postures (N, J), task-frame wrist rpy (M, 3) of the grasps that have one) from a grasps table."""
    if space not in SPACES:
        raise DatabaseError(f"unknown joint space {space!r}; use robot or human")
    columns = SPACES[space][2]
    postures = grasps[columns].to_numpy(dtype=float)
    postures = np.nan_to_num(postures, nan=0.0)
    rpy = grasps[WRIST_RPY_COLUMNS].to_numpy(dtype=float)
    return postures, rpy[np.all(np.isfinite(rpy), axis=1)]


def _grasp_mappings(db: GraspDatabase, grasps: pd.DataFrame) -> tuple[list[str], list[float | None]]:
    """(how each grasp's robot columns were mapped, its subject's hand length or None) from its session or import."""
    sessions = dict(db.conn.execute("SELECT id, metadata FROM sessions").fetchall())
    imports = dict(db.conn.execute("SELECT id, details FROM imports").fetchall())
    mappings, lengths = [], []
    for sid, iid in zip(grasps["session_id"], grasps["import_id"]):
        record = {}
        if pd.notna(sid):
            record = json.loads(sessions.get(int(sid), "{}"))
        elif pd.notna(iid):
            record = json.loads(imports.get(int(iid), "{}"))
        mappings.append(str(record.get("mapping", "joint")))
        length = record.get("hand_length")
        lengths.append(float(length) if length is not None else None)
    return mappings, lengths


def _remap(db: GraspDatabase, grasps: pd.DataFrame, postures: np.ndarray, mapping: str) -> tuple[np.ndarray, int]:
    """Robot postures (N, 15) by ``mapping``: the stored ones where they were made so, the rest re-mapped."""
    from synergrasp.database.retarget import DEFAULT_HAND_LENGTH, default_geometry, map_human

    if mapping not in ("kinematic", "joint"):
        raise DatabaseError(f"unknown mapping {mapping!r}; use kinematic or joint")
    mappings, lengths = _grasp_mappings(db, grasps)
    human = grasps[JOINT_NAMES].to_numpy(dtype=float)
    out = postures.copy()
    redo = np.array([m != mapping for m in mappings])
    for length in {lengths[i] for i in np.flatnonzero(redo)}:
        rows = np.flatnonzero(redo & np.array([x == length for x in lengths]))
        out[rows] = map_human(human[rows], mapping, default_geometry(length or DEFAULT_HAND_LENGTH))
    return out, int(redo.sum())


def extract_synergies(
    db: GraspDatabase, where: dict[str, list[str]] | None = None, settings: SynergySettings | None = None
) -> tuple[SynergyFit, pd.DataFrame]:
    """Synergies of the grasps selected by ``where``; an empty selection is a DatabaseError."""
    settings = settings or SynergySettings()
    grasps = db.grasps(where)
    if grasps.empty:
        described = ", ".join(f"{k}={'|'.join(v)}" for k, v in (where or {}).items()) or "no filter"
        raise DatabaseError(f"no grasps match the selection ({described}) in {db.path}")
    postures, rpy = select_postures(grasps, settings.space)
    remapped = 0
    if settings.space == "robot":
        postures, remapped = _remap(db, grasps, postures, settings.mapping)
    hand, names, _ = SPACES[settings.space]
    source = {
        "kind": "pca",
        "database": str(db.path),
        "where": where or {},
        "space": settings.space,
        **({"mapping": settings.mapping, "remapped_grasps": remapped} if settings.space == "robot" else {}),
        "grasps": int(len(grasps)),
        "grasps_by_source": {str(k): int(v) for k, v in grasps["source"].value_counts().items()},
        "wrist_orientations": int(len(rpy)),
        "created_at": utc_now(),
    }
    if len(rpy) == 0:
        source["wrist_rpy_start_note"] = "no task-frame wrist orientations in the selection: zero orientation"
    return fit_synergies(postures, names, hand, rpy, settings, source), grasps


def _render_scree_plot(path: str | Path, explained_variance_ratio: np.ndarray, n_components: int, title: str = "") -> None:
    """Draw a scree plot PNG to ``path``: variance ratio per component (bars), cumulative (line)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    evr = np.asarray(explained_variance_ratio, dtype=float)
    idx = np.arange(1, len(evr) + 1)
    fig, ax = plt.subplots(figsize=(6, 4), dpi=100)
    colors = ["tab:blue" if i <= n_components else "tab:gray" for i in idx]
    ax.bar(idx, evr, color=colors, label="explained variance ratio")
    ax.plot(idx, np.cumsum(evr), "o-", color="tab:orange", label="cumulative")
    ax.set_xlabel("principal component")
    ax.set_ylabel("fraction of variance")
    ax.set_ylim(0, 1.05)
    ax.set_xticks(idx)
    ax.set_title(title or f"scree plot ({n_components} kept)")
    ax.legend(loc="center right")
    fig.tight_layout()
    fig.savefig(path, format="png")
    plt.close(fig)


def scree_path(json_path: str | Path) -> Path:
    """The scree plot beside a synergies JSON: ``synergies.json`` → ``synergies.scree.png``."""
    json_path = Path(json_path)
    return json_path.with_name(json_path.stem + ".scree.png")


def store_synergies(
    db: GraspDatabase, fit: SynergyFit, grasp_ids: list[int], out: str | Path, graspit_xml: str | Path | None = None
) -> int:
    """Record the set in ``synergy_sets`` and write its JSON, scree plot (and GraspIt XML), all or nothing."""
    from synergrasp.database.published import graspit_xml_text

    out = Path(out)
    targets = [out, scree_path(out)] + ([Path(graspit_xml)] if graspit_xml else [])
    with db.transaction() as cur, contextlib.ExitStack() as files:
        tmp = [files.enter_context(atomic_path(t)) for t in targets]
        set_id = db.add_synergy_set(
            cur, out.stem, fit.synergies.to_dict(), {**fit.synergies.source, "grasp_ids": list(map(int, grasp_ids))}
        )
        fit.synergies.source["synergy_set"] = set_id
        data = fit.synergies.to_dict()
        cur.execute("UPDATE synergy_sets SET data = ? WHERE id = ?", (json.dumps(data), set_id))
        tmp[0].write_text(json.dumps(data, indent=2, allow_nan=False) + "\n")
        _render_scree_plot(tmp[1], fit.explained_variance_ratio_all, fit.synergies.n_components,
                          f"synergy set {set_id}: {fit.synergies.source.get('grasps')} grasps, {fit.synergies.hand}")
        if graspit_xml:
            tmp[2].write_text(graspit_xml_text(fit.synergies))
    return set_id


def variance_accounted_for(x: np.ndarray) -> np.ndarray:
    """Per-group mean-centred PCA: x (n, j, g) samples × joints × groups → (g, min(n, j)) variance ratios."""
    from sklearn.decomposition import PCA

    x = np.asarray(x, dtype=float)
    return np.stack([PCA().fit(x[:, :, g]).explained_variance_ratio_ for g in range(x.shape[2])])
