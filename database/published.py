"""Published synergy sets in, ours out: SynGrasp ``S_matrix.mat`` + ``qm.mat``, GraspIt! eigengrasp XML.

Import keeps each set twice in ``synergy_sets``: in its own joint layout (``hand`` names the
layout) and mapped onto the DLR/HIT Hand II (``dlr_hit_hand_ii``, see
:mod:`synergrasp.database.mapping`): the mean posture is mapped and clamped into the robot's
limits, each eigengrasp is mapped by the linear part and renormalised, and its amplitude limits
are scaled by the same factor, so an amplitude moves the robot as far as it moved the source.

SynGrasp: ``S`` (20 × k) holds the synergies as columns, not unit norm (normalised here), ``qm``
(1 × 20) the mean posture; the files carry no variances, so ``explained_variance_ratio`` is the
columns' squared norms normalised to sum 1 (said so in ``source``); limits are the paper's ±2.

GraspIt! (``<EigenGrasps dimensions="n">``, ``<EG>`` with ``<EigenValue>``, optional ``<Limits>``,
``<DimVals d0=.. >``; ``<ORIGIN>`` the mean): GraspIt normalises each EG on load, and so do we;
missing dimensions are 0; missing limits are the paper's ±2. 20 dimensions are GraspIt's human
hand, 15 the DLR/HIT Hand II, 17 our human hand (our own exports). Exports write the explained
variance ratio as ``EigenValue`` and every number with full precision, so export → import gives
the same vectors.
"""

from __future__ import annotations

import hashlib
from dataclasses import replace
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
from synergrasp.errors import DatabaseError, FormatError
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
    if not (np.all(np.isfinite(s)) and np.all(np.isfinite(qm))):
        raise FormatError(f"SynGrasp S or qm holds non-finite numbers (NaN or inf) in {shown}")
    eig, _ = _unit_rows(s.T, shown)
    return Synergies(
        hand="syngrasp_paradigmatic_20",
        joint_names=SYNGRASP_20,
        mean=qm,
        eigengrasps=eig,
        explained_variance_ratio=None,
        explained_variance_note="SynGrasp's S_matrix.mat and qm.mat carry no variances (the columns' squared norms are not variance)",
        amplitude_limits=np.tile([-SEED_LIMIT, SEED_LIMIT], (len(eig), 1)),
        wrist_rpy_start=np.zeros(3),
        source={"kind": "syngrasp", "files": [str(p) for p in paths]},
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
    if not np.all(np.isfinite(vectors)):
        raise FormatError(f"{path}: an eigengrasp holds non-finite numbers (NaN or inf)")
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
    if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(values)) and np.all(np.isfinite(limits))):
        raise FormatError(f"{path}: the origin, an EigenValue or a limit is not a finite number")
    values = np.array(values)
    note = None
    if np.all(values == 0):
        values, note = None, f"{path.name}: every <EigenValue> is 0 (the file gives no variance)"
    return Synergies(
        hand=hand,
        joint_names=HANDS[hand][0],
        mean=mean,
        eigengrasps=eig,
        explained_variance_ratio=values,
        explained_variance_note=note,
        amplitude_limits=np.array(limits),
        wrist_rpy_start=np.zeros(3),
        source={"kind": "graspit", "file": str(path)},
    )


def graspit_xml_text(synergies: Synergies) -> str:
    """A GraspIt! eigengrasp XML of one of our sets (full-precision numbers)."""
    dims = len(synergies.joint_names)
    root = ET.Element("EigenGrasps", dimensions=str(dims))
    root.append(ET.Comment(f" synergrasp {synergies.hand}: d0..d{dims - 1} = {' '.join(synergies.joint_names)} (rad) "))
    ratios = synergies.explained_variance_ratio
    if ratios is None:
        # GraspIt! needs a number: 0, as CGDB's files have where no variance is known
        ratios = np.zeros(synergies.n_components)
        root.append(ET.Comment(f" no variance known: {synergies.explained_variance_note or 'none given'} "))
    for vector, ratio, (lo, hi) in zip(synergies.eigengrasps, ratios, synergies.amplitude_limits):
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


#: Postures sampled over a published set's amplitude box for its kinematic mapping, and their random seed.
SAMPLES = 400
SAMPLE_SEED = 0


def _human_postures(synergies: Synergies, n: int = SAMPLES, seed: int = SAMPLE_SEED) -> np.ndarray:
    """(n, 17) human postures (rad; unmeasured joints NaN) of a set: mean + Σ aᵢ eᵢ, a uniform in its amplitude box."""
    layout = HANDS[synergies.hand][1]
    lo, hi = synergies.amplitude_limits[:, 0], synergies.amplitude_limits[:, 1]
    a = np.random.default_rng(seed).uniform(lo, hi, (n, synergies.n_components))
    postures = synergies.posture(a)
    return postures if layout is None else layout_to_human(postures, layout)


def _to_robot(synergies: Synergies, mapping: str = "kinematic", clip: bool = False) -> tuple[Synergies, dict]:
    """(the set on the DLR/HIT Hand II, what was found on the way: ``out_of_limits``, ``warnings``).

    ``kinematic``: a published set has no postures, so :data:`SAMPLES` are drawn over its own
    amplitude box, checked against the anatomical limits (clipped with ``clip``), retargeted
    (retarget.py, the default hand) and the robot set is fitted to them (pca.py) with as many
    components as the source; their variance is the sampling's, so ``explained_variance_ratio`` is
    null. ``joint``: the old path, the mean mapped joint by joint and clamped, each eigengrasp mapped
    by the linear part and renormalised, its limits scaled by the same factor.
    """
    from synergrasp.database.anatomy import checked, describe
    from synergrasp.database.pca import SynergySettings, fit_synergies, with_self_collision
    from synergrasp.database.retarget import map_human

    if synergies.hand == ROBOT_HAND:
        robot, notes = with_self_collision(synergies)
        return robot, {"out_of_limits": {}, "warnings": notes}
    if mapping not in ("kinematic", "joint"):
        raise FormatError(f"unknown mapping {mapping!r}; use kinematic or joint")
    layout = HANDS[synergies.hand][1]
    source = {**synergies.source, "mapped_from": synergies.hand, "mapping": mapping}
    if mapping == "joint":
        if layout is None:
            human_mean, human_dirs = synergies.mean, synergies.eigengrasps
        else:
            human_mean = layout_to_human(synergies.mean, layout)
            human_dirs = layout_direction_to_human(synergies.eigengrasps, layout)
        robot_dirs = human_direction_to_robot(human_dirs)
        norms = np.linalg.norm(robot_dirs, axis=1)
        if np.any(norms < 1e-9):
            raise FormatError(f"an eigengrasp of {synergies.hand} does not move any DLR/HIT Hand II joint")
        robot = Synergies(
            hand=ROBOT_HAND, joint_names=ROBOT_JOINT_NAMES, mean=human_to_robot(human_mean),
            eigengrasps=robot_dirs / norms[:, None], explained_variance_ratio=synergies.explained_variance_ratio,
            explained_variance_note=synergies.explained_variance_note,
            amplitude_limits=synergies.amplitude_limits * norms[:, None], wrist_rpy_start=synergies.wrist_rpy_start,
            source=source,
        )
        robot, notes = with_self_collision(robot)
        return robot, {"out_of_limits": {}, "warnings": notes}
    human, counts = checked(_human_postures(synergies), clip)
    notes = [describe(counts, SAMPLES, clip)] if counts else []
    robot = map_human(human, "kinematic")
    k = min(synergies.n_components, len(ROBOT_JOINT_NAMES))
    source |= {"postures": SAMPLES, "posture_seed": SAMPLE_SEED, "clipped": bool(clip)}
    try:
        fit = fit_synergies(robot, ROBOT_JOINT_NAMES, ROBOT_HAND, None, SynergySettings(n_components=k), source)
    except DatabaseError as exc:
        raise FormatError(f"{synergies.hand}: its retargeted postures give no robot set ({exc})") from None
    fitted = replace(fit.synergies, explained_variance_ratio=None, wrist_rpy_start=synergies.wrist_rpy_start,
                     explained_variance_note=(f"fitted to {SAMPLES} postures sampled uniformly over the published set's "
                                              "amplitude box: their variance is the sampling's, not the source's"))
    return fitted, {"out_of_limits": counts, "warnings": notes + fit.warnings}


def import_synergies(db: GraspDatabase, paths: list[str | Path], fmt: str, mapping: str = "kinematic", clip: bool = False,
                     out: str | Path | None = None) -> list[dict]:
    """Import published sets; one record per source ({name, import_id, synergy_sets, skipped, warnings, out_of_limits}).

    Each set is stored in its own layout and on the DLR/HIT Hand II (:func:`_to_robot` by ``mapping``);
    ``out`` also writes the robot set as a synergies JSON (several sets: ``out``'s stem + ``.<name>``).
    Everything is read, checked and mapped before anything is stored or written.
    """
    if fmt == "syngrasp":
        groups = [[Path(p) for p in paths]]
        sets = [read_syngrasp(groups[0])]
    elif fmt == "graspit":
        groups = [[Path(p)] for p in paths]
        sets = [read_graspit_xml(p) for p in paths]
    else:
        raise FormatError(f"unknown synergy format {fmt!r}; use syngrasp or graspit")
    mapped = [_to_robot(native, mapping, clip) for native in sets]
    records = []
    with db.transaction() as cur:
        for files, native, (robot, found) in zip(groups, sets, mapped):
            digest = hashlib.sha256(b"".join(f.read_bytes() for f in sorted(files))).hexdigest()
            name = "+".join(f.stem for f in files)
            record = {"name": name, "warnings": found["warnings"], "out_of_limits": found["out_of_limits"],
                      "robot": robot}
            existing = db.find_import(cur, "synergies", fmt, digest)
            if existing is not None:
                ids = [r[0] for r in cur.execute("SELECT id FROM synergy_sets WHERE import_id = ?", (existing,))]
                records.append(record | {"import_id": existing, "synergy_sets": ids, "skipped": True})
                continue
            import_id = db.add_import(cur, "synergies", fmt, ", ".join(map(str, files)), digest,
                                      {"hand": native.hand, "n_components": native.n_components, "mapping": mapping,
                                       "out_of_limits": found["out_of_limits"], "clipped": bool(clip)})
            ids = []
            for synergies in (native, robot) if native.hand != ROBOT_HAND else (robot,):
                ids.append(db.add_synergy_set(cur, f"{name} ({synergies.hand})", synergies.to_dict(),
                                              {"kind": "import", "format": fmt, "files": list(map(str, files))}, import_id))
            records.append(record | {"import_id": import_id, "synergy_sets": ids, "skipped": False})
    if out is not None:
        out = Path(out)
        for r in records:
            r["out"] = str(out if len(records) == 1 else out.with_name(f"{out.stem}.{r['name']}{out.suffix}"))
            r["robot"].save(r["out"])
    for r in records:
        r["robot"] = r["robot"].to_dict()
    return records
