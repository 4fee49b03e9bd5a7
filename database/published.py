"""Published synergy sets in, ours out: SynGrasp ``S_matrix.mat`` + ``qm.mat``, GraspIt! eigengrasp XML.

Import keeps each set twice in ``synergy_sets``: in its own joint layout (``hand`` names the
layout) and mapped onto the DLR/HIT Hand II (``dlr_hit_hand_ii``, see
:mod:`synergrasp.database.mapping`): the mean posture is mapped and clamped into the robot's
limits, each eigengrasp is mapped by the linear part and renormalised, and its amplitude limits
are scaled by the same factor, so an amplitude moves the robot as far as it moved the source.

SynGrasp: ``S`` (20 × k) holds the synergies as columns, not unit norm (normalised here), ``qm``
(1 × 20) the mean posture; the files carry no variances, so ``explained_variance_ratio`` is the
columns' squared norms normalised to sum 1 (said so in ``source``); limits are the seed's ±2.

GraspIt! (``<EigenGrasps dimensions="n">``, ``<EG>`` with ``<EigenValue>``, optional ``<Limits>``,
``<DimVals d0=.. >``; ``<ORIGIN>`` the mean): GraspIt normalises each EG on load, and so do we;
missing dimensions are 0; missing limits are the seed's ±2. 20 dimensions are GraspIt's human
hand, 15 the DLR/HIT Hand II, 17 our human hand (our own exports). Exports write the explained
variance ratio as ``EigenValue`` and every number with full precision, so export → import gives
the same vectors.
"""

from __future__ import annotations

import hashlib
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from synergrasp.database.mapping import (
    GRASPIT_20,
    ROBOT_JOINT_NAMES,
    SYNGRASP_20,
    human_direction_to_robot,
    human_to_robot,
    layout_direction_to_human,
    layout_to_human,
)
from synergrasp.database.matfile import load_mat
from synergrasp.database.store import GraspDatabase
from synergrasp.errors import FormatError
from synergrasp.estimation.handmodel import JOINT_NAMES
from synergrasp.synergies import HUMAN_HAND, ROBOT_HAND, Synergies

SEED_LIMIT = 2.0
#: hand name → (joint names, mapping layout or None when it is one of ours).
HANDS = {
    "syngrasp_paradigmatic_20": (SYNGRASP_20, "syngrasp_20"),
    "graspit_human_20": (GRASPIT_20, "graspit_20"),
    ROBOT_HAND: (ROBOT_JOINT_NAMES, None),
    HUMAN_HAND: (JOINT_NAMES, None),
}
_BY_DIMENSION = {20: "graspit_human_20", 15: ROBOT_HAND, 17: HUMAN_HAND}


def _unit_rows(vectors: np.ndarray, path) -> tuple[np.ndarray, np.ndarray]:
    norms = np.linalg.norm(vectors, axis=1)
    if np.any(norms < 1e-12):
        raise FormatError(f"{path}: an eigengrasp is all zeros")
    return vectors / norms[:, None], norms


def read_syngrasp(paths: list[str | Path]) -> Synergies:
    """A SynGrasp set from its ``S`` and ``qm`` variables (in one file or two)."""
    found: dict[str, np.ndarray] = {}
    for path in paths:
        data = load_mat(path)
        for name in ("S", "qm"):
            if name in data:
                found[name] = np.asarray(data[name], dtype=float)
        if not {"S", "qm"} & set(data):
            raise FormatError(f"{path}: no SynGrasp variable S or qm (it has {', '.join(data) or 'none'})")
    shown = ", ".join(str(p) for p in paths)
    if "S" not in found or "qm" not in found:
        missing = " and ".join(n for n in ("S", "qm") if n not in found)
        raise FormatError(f"SynGrasp import needs S_matrix.mat and qm.mat: {missing} missing in {shown}")
    s, qm = found["S"], found["qm"].reshape(-1)
    if s.ndim != 2 or s.shape[0] != 20 or qm.shape != (20,):
        raise FormatError(f"SynGrasp S must be 20 × k and qm 1 × 20 (got {s.shape} and {found['qm'].shape})")
    eig, norms = _unit_rows(s.T, shown)
    weights = norms**2
    return Synergies(
        hand="syngrasp_paradigmatic_20",
        joint_names=SYNGRASP_20,
        mean=qm,
        eigengrasps=eig,
        explained_variance_ratio=weights / weights.sum(),
        amplitude_limits=np.tile([-SEED_LIMIT, SEED_LIMIT], (len(eig), 1)),
        wrist_rpy_start=np.zeros(3),
        source={
            "kind": "syngrasp",
            "files": [str(p) for p in paths],
            "explained_variance_ratio": "squared column norms of S, normalised (the files carry no variances)",
        },
    )


def _dimvals(element: ET.Element | None, dims: int, path) -> np.ndarray:
    out = np.zeros(dims)
    if element is None:
        return out
    for key, text in element.attrib.items():
        if not key.startswith("d") or not key[1:].isdigit() or int(key[1:]) >= dims:
            raise FormatError(f"{path}: DimVals attribute {key!r} outside the {dims} dimensions")
        try:
            out[int(key[1:])] = float(text)
        except ValueError:
            raise FormatError(f"{path}: DimVals {key}={text!r} is not a number") from None
    return out


def read_graspit_xml(path: str | Path) -> Synergies:
    """A GraspIt! eigengrasp file as a synergy set in its own joint layout."""
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except OSError as exc:
        raise FormatError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except ET.ParseError as exc:
        raise FormatError(f"{path}: not XML ({exc})") from None
    if root.tag != "EigenGrasps":
        raise FormatError(f"{path}: not a GraspIt! eigengrasp file (root <{root.tag}>, expected <EigenGrasps>)")
    try:
        dims = int(root.get("dimensions", ""))
    except ValueError:
        raise FormatError(f"{path}: <EigenGrasps> lacks a numeric dimensions attribute") from None
    if dims not in _BY_DIMENSION:
        raise FormatError(f"{path}: {dims} dimensions is no hand we know (20 GraspIt human, 15 DLR/HIT II, 17 ours)")
    hand = _BY_DIMENSION[dims]
    egs = root.findall("EG")
    if not egs:
        raise FormatError(f"{path}: no <EG> eigengrasps")
    vectors = np.array([_dimvals(eg.find("DimVals"), dims, path) for eg in egs])
    eig, _ = _unit_rows(vectors, path)
    values, limits = [], []
    for eg in egs:
        value = eg.find("EigenValue")
        lim = eg.find("Limits")
        try:
            values.append(float(value.get("value")) if value is not None else 0.0)
            limits.append([float(lim.get("min")), float(lim.get("max"))] if lim is not None else [-SEED_LIMIT, SEED_LIMIT])
        except (TypeError, ValueError):
            raise FormatError(f"{path}: a malformed <EigenValue> or <Limits>") from None
    origin = root.find("ORIGIN")
    mean = _dimvals(origin.find("DimVals") if origin is not None else None, dims, path)
    return Synergies(
        hand=hand,
        joint_names=HANDS[hand][0],
        mean=mean,
        eigengrasps=eig,
        explained_variance_ratio=np.array(values),
        amplitude_limits=np.array(limits),
        wrist_rpy_start=np.zeros(3),
        source={"kind": "graspit", "file": str(path)},
    )


def graspit_xml_text(synergies: Synergies) -> str:
    """A GraspIt! eigengrasp XML of one of our sets (full-precision numbers)."""
    dims = len(synergies.joint_names)
    root = ET.Element("EigenGrasps", dimensions=str(dims))
    root.append(ET.Comment(f" synergrasp {synergies.hand}: d0..d{dims - 1} = {' '.join(synergies.joint_names)} (rad) "))
    for vector, ratio, (lo, hi) in zip(synergies.eigengrasps, synergies.explained_variance_ratio, synergies.amplitude_limits):
        eg = ET.SubElement(root, "EG")
        ET.SubElement(eg, "EigenValue", value=repr(float(ratio)))
        ET.SubElement(eg, "Limits", min=repr(float(lo)), max=repr(float(hi)))
        ET.SubElement(eg, "DimVals", {f"d{i}": repr(float(v)) for i, v in enumerate(vector)})
    origin = ET.SubElement(root, "ORIGIN")
    ET.SubElement(origin, "EigenValue", value="0.0")
    ET.SubElement(origin, "DimVals", {f"d{i}": repr(float(v)) for i, v in enumerate(synergies.mean)})
    ET.indent(root, space="\t")
    return '<?xml version="1.0" ?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def write_graspit_xml(path: str | Path, synergies: Synergies) -> None:
    from synergrasp.atomic import atomic_path

    with atomic_path(path) as tmp:
        tmp.write_text(graspit_xml_text(synergies))


def to_robot(synergies: Synergies) -> Synergies:
    """The set mapped onto the DLR/HIT Hand II (mean clamped into its limits, directions renormalised)."""
    if synergies.hand == ROBOT_HAND:
        return synergies
    layout = HANDS[synergies.hand][1]
    if layout is None:
        human_mean, human_dirs = synergies.mean, synergies.eigengrasps
    else:
        human_mean = layout_to_human(synergies.mean, layout)
        human_dirs = layout_direction_to_human(synergies.eigengrasps, layout)
    robot_dirs = human_direction_to_robot(human_dirs)
    norms = np.linalg.norm(robot_dirs, axis=1)
    if np.any(norms < 1e-9):
        raise FormatError(f"an eigengrasp of {synergies.hand} does not move any DLR/HIT Hand II joint")
    return Synergies(
        hand=ROBOT_HAND,
        joint_names=ROBOT_JOINT_NAMES,
        mean=human_to_robot(human_mean),
        eigengrasps=robot_dirs / norms[:, None],
        explained_variance_ratio=synergies.explained_variance_ratio,
        amplitude_limits=synergies.amplitude_limits * norms[:, None],
        wrist_rpy_start=synergies.wrist_rpy_start,
        source={**synergies.source, "mapped_from": synergies.hand},
    )


def import_synergies(db: GraspDatabase, paths: list[str | Path], fmt: str) -> list[dict]:
    """Import published sets; returns one record per stored set ({id, hand, name, skipped})."""
    if fmt == "syngrasp":
        groups = [[Path(p) for p in paths]]
        sets = [read_syngrasp(groups[0])]
    elif fmt == "graspit":
        groups = [[Path(p)] for p in paths]
        sets = [read_graspit_xml(p) for p in paths]
    else:
        raise FormatError(f"unknown synergy format {fmt!r}; use syngrasp or graspit")
    records = []
    with db.transaction() as cur:
        for files, native in zip(groups, sets):
            digest = hashlib.sha256(b"".join(f.read_bytes() for f in sorted(files))).hexdigest()
            name = "+".join(f.stem for f in files)
            existing = db.find_import(cur, "synergies", fmt, digest)
            if existing is not None:
                ids = [r[0] for r in cur.execute("SELECT id FROM synergy_sets WHERE import_id = ?", (existing,))]
                records.append({"name": name, "import_id": existing, "synergy_sets": ids, "skipped": True})
                continue
            import_id = db.add_import(cur, "synergies", fmt, ", ".join(map(str, files)), digest,
                                      {"hand": native.hand, "n_components": native.n_components})
            ids = []
            for synergies in (native, to_robot(native)) if native.hand != ROBOT_HAND else (native,):
                data = synergies.to_dict()
                ids.append(db.add_synergy_set(cur, f"{name} ({synergies.hand})", data,
                                              {"kind": "import", "format": fmt, "files": list(map(str, files))}, import_id))
            records.append({"name": name, "import_id": import_id, "synergy_sets": ids, "skipped": False})
    return records
