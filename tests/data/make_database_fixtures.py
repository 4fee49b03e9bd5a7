"""Writes the database tests' fixtures: synthetic data in the published formats, our own numbers.

Run from the repository root: ``python tests/data/make_database_fixtures.py``. The West–Hogan-style
files hold 2 subjects × 2 objects × 2 repetitions of a minimum-jerk close from a rest posture to a
known grasp posture (flexion negative, as in that dataset), the truth in ``glove_truth.json``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import scipy.io

HERE = Path(__file__).resolve().parent


def min_jerk(s: np.ndarray) -> np.ndarray:
    s = np.clip(s, 0.0, 1.0)
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def west_hogan(rng: np.random.Generator) -> None:
    xs = np.empty((2, 2), dtype=object)
    ts = np.empty((2, 2), dtype=object)
    truth = {}
    for s in range(2):
        for o in range(2):
            x_parts, t_parts = [], []
            for r in range(2):
                t = np.arange(4.0 + rng.uniform(0, 0.3), 9.0, 0.04)
                rest = rng.normal(0.0, 0.05, 23)
                grasp = rest + rng.uniform(-1.2, 0.2, 23)
                close = min_jerk((t - t[0] - 1.0) / 1.5)[:, None]
                x = np.round(rest + close * (grasp - rest), 3)
                x_parts.append(x)
                t_parts.append(t)
                truth[f"{s + 1}/{o + 1}/{r + 1}"] = grasp.tolist()
            xs[s, o] = np.vstack(x_parts)
            ts[s, o] = np.concatenate(t_parts)[:, None]
    scipy.io.savemat(HERE / "X_R2G_SUBJECTbyOBJECT_raw.mat", {"X_R2G_SUBJECTbyOBJECT": xs}, do_compression=True)
    scipy.io.savemat(HERE / "t_R2G_SUBJECTbyOBJECT_raw.mat", {"t_R2G_SUBJECTbyOBJECT": ts}, do_compression=True)
    (HERE / "glove_truth.json").write_text(json.dumps(truth, indent=1) + "\n")


def syngrasp(rng: np.random.Generator) -> None:
    s = rng.normal(0.0, 0.3, (20, 3))
    s[8] = 0.0
    scipy.io.savemat(HERE / "S_matrix.mat", {"S": s})
    scipy.io.savemat(HERE / "qm.mat", {"qm": rng.uniform(0.0, 1.0, (1, 20))})


def graspit(rng: np.random.Generator) -> None:
    lines = ['<?xml version="1.0" ?>', '<EigenGrasps dimensions="20">']
    for value in (0.6, 0.2):
        dims = " ".join(f'd{i}="{v:.4f}"' for i, v in enumerate(rng.uniform(-1, 1, 20)))
        lines += ["\t<EG>", f'\t\t<EigenValue value="{value}"/>', '\t\t<Limits min="-3.0" max="3.0"/>',
                  f"\t\t<DimVals {dims}/>", "\t</EG>"]
    dims = " ".join(f'd{i}="{v:.4f}"' for i, v in enumerate(rng.uniform(0, 1, 20)))
    lines += ["\t<ORIGIN>", '\t\t<EigenValue value="0.0"/>', f"\t\t<DimVals {dims}/>", "\t</ORIGIN>", "</EigenGrasps>"]
    (HERE / "graspit_eigen.xml").write_text("\n".join(lines) + "\n")


def glove_csv(rng: np.random.Generator) -> None:
    from synergrasp.database.mapping import CYBERGLOVE_23

    rows = ["subject,object,grasp_type,trial,t," + ",".join(CYBERGLOVE_23) + ",wrist_task_roll,wrist_task_pitch,wrist_task_yaw"]
    for trial in (1, 2, 3):
        grasp = rng.uniform(0.0, 1.2, 23)
        for t in np.arange(0.0, 3.0, 0.1):
            x = min_jerk(np.array((t - 0.5) / 1.0)) * grasp
            rows.append(f"7,mug,power,{trial},{t:.2f}," + ",".join(f"{v:.5f}" for v in x) + ",-1.5,0.1,0.2")
    (HERE / "glove.csv").write_text("\n".join(rows) + "\n")


if __name__ == "__main__":
    rng = np.random.default_rng(2024)
    west_hogan(rng)
    syngrasp(rng)
    graspit(rng)
    glove_csv(rng)
