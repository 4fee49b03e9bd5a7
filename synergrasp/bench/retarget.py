"""``synergrasp bench retarget``: the kinematic retargeting (database/retarget.py) on human postures with known targets.

Postures: the West–Hogan CyberGlove grasps (140 real grasps, when ../shared/reference is present,
mapped onto the 17-joint model and read by the default hand) and the generated study's grasp
postures (the generator's ground truth: every grasp type × the catalogue's ball, cylinder and box ×
subjects of their own hand size × trials, with the subject's hand).

- ``median_ms_per_posture``: wall time of the retargeting per posture (batches of each source,
  the median over repeats), after JIT compilation, on one core (BLAS limited to one thread);
  ``median_cpu_ms_per_posture``: the same runs' CPU time of this thread (what a loaded machine
  does not inflate: the target's "on one core");
- ``fingertip_error_m``: per source, the median distance of the robot fingertips from their targets
  (the human fingertips from their finger bases, mapped onto the robot's fingers: retarget.py);
- ``pinch_kept``: of the human pinches (thumb and index tips ≤ 3 cm apart), the share whose robot
  thumb and index distal links come within 1 cm (surface to surface), over both sources;
- ``thumb_share_robot`` / ``thumb_share_human``: per source, the thumb joints' share of the first two
  eigengrasps' squared norm, of the PCA of the retargeted postures and of the human ones;
- ``self_colliding`` (per source): the share of robot postures whose fingers or palm interpenetrate by
  more than 1 mm; ``without_self_collision_penalty``: the error and that share with the penalty off
  (what keeping the hand free of itself costs in fingertip error);
- ``joint_mapping``: the same figures for the old joint-by-joint mapping, for comparison;
- ``error_sources``: West–Hogan's error and self-collision with the penalty as it is (2 mm of
  clearance), on interpenetration only, and off, on the recorded and on the clipped glove angles;
- ``peer``: dex-retargeting's DexPilot optimizer (bench/dex_peer.py, on the hand's URDF from
  robot/hand_urdf.py) on the same postures in the same process, with the same fingertip targets and
  warm starts, scored by the same figures; without it installed (the optional ``peers`` extra),
  ``run: false`` and a note, and its published 13–23 ms per frame.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from synergrasp.hardware import HAND_FINGERS

REFERENCE = Path(__file__).resolve().parents[2].parent / "shared" / "reference"
PEER_MS_PER_FRAME = (13.0, 23.0)


def west_hogan_postures() -> np.ndarray | None:
    """(140, 17) rad, unmeasured joints 0, or None without the reference data."""
    from synergrasp.database.glove import read_west_hogan

    path = REFERENCE / "handdata" / "west_hogan_cyberglove" / "X_R2G_SUBJECTbyOBJECT_raw.mat"
    if not path.is_file():
        return None
    return np.nan_to_num(np.array([g.human for g in read_west_hogan(path)]))


def study_postures(subjects: int, trials: int) -> tuple[np.ndarray, list]:
    """The generated study's grasp postures (N, 17) rad and each one's hand geometry."""
    from synergrasp.datasets.generator import subject_traits
    from synergrasp.datasets.grasptypes import STYLES, grasp_target
    from synergrasp.estimation.handmodel import HandGeometry

    postures, hands = [], []
    for subject in range(1, subjects + 1):
        geometry = HandGeometry.reference().scaled(subject_traits(subject)[0])
        for grasp in STYLES:
            for obj in ("ball", "cylinder", "box"):
                for trial in range(trials):
                    rng = np.random.default_rng([subject, trial, len(postures)])
                    postures.append(grasp_target(grasp, obj, geometry, rng=rng).posture)
                    hands.append(geometry)
    return np.array(postures), hands


def _pca_thumb_share(x: np.ndarray, names: list[str]) -> float:
    from sklearn.decomposition import PCA

    from synergrasp.database.retarget import thumb_share

    return thumb_share(PCA(n_components=2).fit(x).components_, names)


def _distal_gap(q: np.ndarray) -> np.ndarray:
    from synergrasp.robot_hand.self_collision import segment_distance
    from synergrasp.robot_hand.model import forward_hand_frame, hand_model

    hand = hand_model()
    seg = forward_hand_frame(hand, q).segments
    return segment_distance(seg[:, 2, 0], seg[:, 2, 1], seg[:, 5, 0], seg[:, 5, 1]) - 2 * hand.radius


def _groups(hands: list) -> list[list[int]]:
    """Rows sharing one hand geometry (the same object), in order of first appearance."""
    groups: dict[int, list[int]] = {}
    for i, g in enumerate(hands):
        groups.setdefault(id(g), []).append(i)
    return list(groups.values())


def _targets(human: np.ndarray, hands: list) -> np.ndarray:
    """The fingertip targets (N, 5, 3) every solver is scored against (database/retarget.py's, each row's hand)."""
    from synergrasp.database.retarget import human_targets

    out = np.empty((len(human), 5, 3))
    for rows in _groups(hands):
        out[rows] = human_targets(human[rows], hands[rows[0]])
    return out


def _figures(human: np.ndarray, hands: list, robot: np.ndarray) -> dict:
    """Accuracy figures of robot postures (N, 15) retargeted from human postures (N, 17) with their hands."""
    from synergrasp.database.retarget import robot_tips, thumb_finger_distances
    from synergrasp.estimation.handmodel import JOINT_NAMES
    from synergrasp.robot_hand.self_collision import self_clearances
    from synergrasp.robot_hand.model import JOINT_NAMES as ROBOT_NAMES
    from synergrasp.robot_hand.model import hand_model

    hand = hand_model()
    errors = np.linalg.norm(robot_tips(robot) - _targets(human, hands), axis=-1)
    pinch = np.empty(len(human), dtype=bool)
    for rows in _groups(hands):
        pinch[rows] = thumb_finger_distances(human[rows], hands[rows[0]])[:, 0] <= 0.03
    gap = _distal_gap(robot)
    clearance = self_clearances(hand, robot).min(axis=1)
    return {
        "fingertip_error_m": float(np.median(errors)), "fingertip_error_p90_m": float(np.percentile(errors, 90)),
        "fingertip_error_per_finger_m": dict(zip(HAND_FINGERS, np.median(errors, axis=0).tolist())),
        "pinches": int(pinch.sum()), "pinches_kept": int((gap[pinch] <= 0.01).sum()),
        "thumb_share_robot": _pca_thumb_share(robot, ROBOT_NAMES), "thumb_share_human": _pca_thumb_share(human, JOINT_NAMES),
        "self_colliding": float((clearance < -0.001).mean()),
        "self_penetration_median_m": float(np.median(np.maximum(-clearance, 0.0))),
        "within_limits": bool(np.all((robot >= hand.lower - 1e-9) & (robot <= hand.upper + 1e-9))),
        "postures": int(len(human)),
    }


def _source_figures(human: np.ndarray, hands: list, mapping: str, repeats: int, settings=None) -> dict:
    from threadpoolctl import threadpool_limits

    from synergrasp.database.retarget import map_human

    robot = np.empty((len(human), 15))
    times, cpu = [], []
    for _ in range(repeats):
        with threadpool_limits(limits=1, user_api="blas"):
            start, start_cpu = time.perf_counter(), time.thread_time()
            for rows in _groups(hands):
                robot[rows] = map_human(human[rows], mapping, hands[rows[0]], settings)
            times.append(1e3 * (time.perf_counter() - start) / len(human))
            cpu.append(1e3 * (time.thread_time() - start_cpu) / len(human))
    return {"ms_per_posture": float(np.median(times)), "cpu_ms_per_posture": float(np.median(cpu)),
            **_figures(human, hands, robot)}


def _peer_figures(sources: dict) -> dict:
    """dex-retargeting on the same postures, targets and warm starts (bench/dex_peer.py), or why it was not run."""
    from synergrasp.bench import dex_peer

    if not dex_peer.installed():
        return {"name": dex_peer.NAME, "run": False, "note": "dex-retargeting not installed (pip install '.[peers]')",
                "published_ms_per_frame": list(PEER_MS_PER_FRAME)}
    from threadpoolctl import threadpool_limits

    from synergrasp.database.mapping import human_to_robot

    peer = dex_peer.DexPilotPeer()
    per_source = {}
    with threadpool_limits(limits=1, user_api="blas"):
        human, hands = next(iter(sources.values()))
        peer.retarget(_targets(human[:1], hands[:1]), human_to_robot(human[:1]))   # the first call's set-up, timed apart
        for name, (human, hands) in sources.items():
            robot, wall, cpu = peer.retarget(_targets(human, hands), human_to_robot(human))
            per_source[name] = {"ms_per_posture": float(np.median(wall)), "cpu_ms_per_posture": float(np.median(cpu)),
                                **_figures(human, hands, robot)}
    total = sum(s["postures"] for s in per_source.values())
    return {"name": dex_peer.NAME, "version": peer.version, "run": True,
            "median_ms_per_posture": sum(s["ms_per_posture"] * s["postures"] for s in per_source.values()) / total,
            "median_cpu_ms_per_posture": sum(s["cpu_ms_per_posture"] * s["postures"] for s in per_source.values()) / total,
            "fingertip_error_m": {k: s["fingertip_error_m"] for k, s in per_source.items()},
            "self_colliding": {k: s["self_colliding"] for k, s in per_source.items()},
            "pinch_kept": _pinch_share(per_source), "per_source": per_source,
            "published_ms_per_frame": list(PEER_MS_PER_FRAME)}


def _pinch_share(per_source: dict) -> float | None:
    pinches = sum(s["pinches"] for s in per_source.values())
    return sum(s["pinches_kept"] for s in per_source.values()) / pinches if pinches else None


def run(quick: bool = False) -> dict:
    from synergrasp.database.retarget import RetargetSettings, default_geometry, retarget

    retarget(np.zeros((1, 17)))  # JIT compilation, timed apart
    sources = {}
    wh = west_hogan_postures()
    if wh is not None:
        sources["west_hogan"] = (wh, [default_geometry()] * len(wh))
    sources["generated_study"] = study_postures(2 if quick else 4, 1 if quick else 2)
    repeats = 1 if quick else 3
    figures = {m: {name: _source_figures(h, g, m, repeats) for name, (h, g) in sources.items()} for m in ("kinematic", "joint")}
    # what the self-collision penalty costs: the same solve with it (almost) off
    loose = RetargetSettings(collision_weight=1e-9)
    free = {name: _source_figures(h, g, "kinematic", 1, loose) for name, (h, g) in sources.items()}
    error_sources = _error_sources(sources["west_hogan"]) if "west_hogan" in sources else None
    ours = figures["kinematic"]
    pinches = sum(s["pinches"] for s in ours.values())
    total = sum(s["postures"] for s in ours.values())
    ms = sum(s["ms_per_posture"] * s["postures"] for s in ours.values()) / total
    return {
        "median_ms_per_posture": ms,
        "median_cpu_ms_per_posture": sum(s["cpu_ms_per_posture"] * s["postures"] for s in ours.values()) / total,
        "fingertip_error_m": {k: s["fingertip_error_m"] for k, s in ours.items()},
        "pinch_kept": _pinch_share(ours),
        "pinches": pinches,
        "thumb_share_robot": {k: s["thumb_share_robot"] for k, s in ours.items()},
        "thumb_share_human": {k: s["thumb_share_human"] for k, s in ours.items()},
        "self_colliding": {k: s["self_colliding"] for k, s in ours.items()},
        "per_source": ours,
        "joint_mapping": figures["joint"],
        "without_self_collision_penalty": {k: {"fingertip_error_m": v["fingertip_error_m"], "self_colliding": v["self_colliding"]}
                                           for k, v in free.items()},
        "error_sources": error_sources,
        "peer": _peer_figures(sources),
    }


def _error_sources(source: tuple) -> dict:
    """What West–Hogan's fingertip error is made of: the solve with the default penalty (2 mm of clearance), with
    the penalty on interpenetration only (margin 0) and without it, on the glove angles as recorded and clipped
    into the anatomical limits (what ``--clip`` does); each {fingertip_error_m, self_colliding, …}."""
    from synergrasp.database.retarget import RetargetSettings
    from synergrasp.estimation.handmodel import clip_joints

    human, hands = source
    variants = {"default": RetargetSettings(), "penetration_only": RetargetSettings(collision_margin=0.0),
                "no_penalty": RetargetSettings(collision_weight=1e-9)}
    keys = ("fingertip_error_m", "fingertip_error_per_finger_m", "self_colliding", "self_penetration_median_m")
    out = {}
    for name, h in (("recorded", human), ("clipped", clip_joints(human))):
        out[name] = {}
        for variant, settings in variants.items():
            figures = _source_figures(h, hands, "kinematic", 1, settings)
            out[name][variant] = {k: figures[k] for k in keys}
    return out
