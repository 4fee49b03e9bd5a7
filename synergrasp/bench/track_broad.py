"""``synergrasp bench track --study broad``: the estimation stage on hands, markers and cameras it
was not tuned on.

Sessions: every grasp type on every catalogue object, each with one of three hand shapes and one of
three camera conditions (overhead 2–20°, mid 20–40°, oblique 40–60° from straight down, 0.5–1.2 m),
cycling so every hand meets every camera; per-finger proportions, 8–12 mm markers raised 5–12 mm
off the bone axis, a calibration posture that is not flat and table edges in view
(:mod:`synergrasp.datasets.variation`). Everything is drawn from the held-out seeds
(:data:`~synergrasp.datasets.variation.HELD_OUT_SEEDS`), which no tuning has used; ``seeds="tuning"``
draws the same study from :data:`~synergrasp.datasets.variation.TUNING_SEEDS` instead, the one
any setting may be chosen on (``synergrasp bench track --study broad --seeds tuning``). The tracker
runs with its default settings (it is not told the markers' size or height).

Figures: the plain ``bench track`` keys (see :mod:`synergrasp.bench.track`) at the top level and,
under ``conditions``, per grasp type, object, hand and camera condition; besides them

- ``worst_flexion_hold_deg``: over sessions, the worst long finger's mean |total-flexion error|
  (MCP + PIP + DIP) in the hold, among the fingers the camera sees in the hold;
  ``sessions_flexion_over_8deg`` counts the sessions above 8°; ``hidden_flexion_hold_deg`` the
  worst error of fingers hidden through the whole hold (reported apart: the prior's guess);
- ``detection_recall``: visible markers (the truth's rule) matched within 4 px by the detections
  the tracker got, one-to-one per frame;
- ``max_true_flexion_deg``: the deepest long-finger total flexion of the study's grasps.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

from synergrasp.errors import SynergraspError

from synergrasp.bench.track import _aggregate, _session_figures

MATCH_PX = 4.0


def _row(gen, result, rig) -> dict:
    from synergrasp.capture.camera import Intrinsics
    from synergrasp.datasets.evaluation import detection_recall, hold_flexion_errors
    from synergrasp.datasets.truth import read_truth

    truth = read_truth(gen.truth)
    row = _session_figures(result, gen.truth)
    flex = hold_flexion_errors(result.trajectory, truth, result.calibration.geometry.dip_ratio)
    seen = [v["error_deg"] for v in flex.values() if v["seen"] and v["error_deg"] is not None]
    hidden = [v["error_deg"] for v in flex.values() if not v["seen"] and v["error_deg"] is not None]
    i = truth.meta["intrinsics"]
    k = Intrinsics(i["width"], i["height"], i["fx"], i["fy"], i["cx"], i["cy"])
    row["recall"] = detection_recall(result.detections, truth, k, MATCH_PX)
    row["flexion"] = flex
    row["worst_seen_deg"] = max(seen) if seen else None
    row["worst_hidden_deg"] = max(hidden) if hidden else None
    row["max_true_deg"] = max(v["true_deg"] for v in flex.values() if v["true_deg"] is not None)
    row["problems"] = list(result.problems)
    return row


def _figures(rows: list[dict], seconds: float) -> dict:
    seen = [r["worst_seen_deg"] for r in rows if r["worst_seen_deg"] is not None]
    hidden = [r["worst_hidden_deg"] for r in rows if r["worst_hidden_deg"] is not None]
    hit, total = (sum(r["recall"][i] for r in rows) for i in (0, 1))
    return {
        **_aggregate(rows, seconds),
        "worst_flexion_hold_deg": max(seen) if seen else None,
        "sessions_flexion_over_8deg": sum(1 for s in seen if s > 8.0),
        "hidden_flexion_hold_deg": max(hidden) if hidden else None,
        "fingers_hidden_in_hold": sum(1 for r in rows for v in r["flexion"].values() if not v["seen"]),
        "detection_recall": hit / total if total else None,
        "max_true_flexion_deg": max(r["max_true_deg"] for r in rows),
    }


#: The seed sets the study can draw from (``--seeds``): held out (the figures) or tuning.
SEED_SETS = ("held-out", "tuning")


def run(quick: bool = False, seeds: str = "held-out") -> dict:
    """The broad study's figures (see the module docstring); ``quick``: one object per grasp type;
    ``seeds``: one of :data:`SEED_SETS`."""
    from synergrasp.datasets.generator import SessionSpec, generate_session
    from synergrasp.datasets.grasptypes import GRASP_TYPES
    from synergrasp.datasets.variation import HELD_OUT_SEEDS, TUNING_SEEDS, broad_rigs
    from synergrasp.estimation.pipeline import process_session
    from synergrasp.synthesis.objects import CATALOGUE

    objects = ["cylinder"] if quick else list(CATALOGUE)
    if seeds not in SEED_SETS:
        raise SynergraspError(f"unknown seed set {seeds!r}; choose one of {', '.join(SEED_SETS)}")
    plan = broad_rigs(list(GRASP_TYPES), objects, seeds=HELD_OUT_SEEDS if seeds == "held-out" else TUNING_SEEDS)
    rows, seconds, table = [], [], []
    with tempfile.TemporaryDirectory(prefix="synergrasp-bench-broad-") as tmp:
        for k, (grasp, obj, hand, camera, seed, rig) in enumerate(plan):
            spec = SessionSpec(subject=k + 1, object=obj, grasp_type=grasp, trial=1, seed=seed, rig=rig)
            gen = generate_session(spec, Path(tmp))
            if hasattr(os, "sync"):
                os.sync()
            t0 = time.perf_counter()
            result = process_session(gen.mcap, keep_detections=True)
            seconds.append(time.perf_counter() - t0)
            r = _row(gen, result, rig)
            r["conditions"] = {"grasp": grasp, "object": obj, "hand": hand, "camera": camera}
            rows.append(r)
            table.append({
                "session": gen.name, "seed": seed, **r["conditions"],
                "camera_tilt_deg": round(rig.camera.tilt_deg, 1), "camera_distance_m": round(rig.camera.distance_m, 3),
                "marker_diameter_mm": round(1000 * rig.hand.marker_diameter_m, 1),
                "marker_height_mm": round(1000 * rig.hand.marker_height_m, 1),
                "joint_rmse_deg": r["joint_rmse_deg"], "grasp_posture_error_deg": r["grasp_error_deg"],
                "wrist_rmse_mm": r["wrist_rmse_mm"], "lost_frames": r["lost"],
                "worst_flexion_hold_deg": r["worst_seen_deg"], "hidden_flexion_hold_deg": r["worst_hidden_deg"],
                "flexion_hold": {f: v["error_deg"] for f, v in r["flexion"].items()},
                "hidden_in_hold": [f for f, v in r["flexion"].items() if not v["seen"]],
                "detection_recall": r["recall"][0] / r["recall"][1] if r["recall"][1] else None,
                "problems": r["problems"],
            })
            gen.mcap.unlink()
    figures = _figures(rows, sum(seconds))
    conditions = {}
    for key in ("grasp", "object", "hand", "camera"):
        for value in dict.fromkeys(r["conditions"][key] for r in rows):
            pick = [i for i, r in enumerate(rows) if r["conditions"][key] == value]
            conditions[f"{key}:{value}"] = _figures([rows[i] for i in pick], sum(seconds[i] for i in pick))
    figures["conditions"] = conditions
    figures["per_session"] = table
    figures["study"] = "broad"
    figures["seeds"] = seeds
    return figures
