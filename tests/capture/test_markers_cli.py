"""``synergrasp detect``: a small session written with the capture writer, detected end to end."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from synergrasp.capture.markers import DETECTION_COLUMNS
from synergrasp.cli import main

from test_markers import INTR, make_frame, marker_grid


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    from synergrasp.capture.writer import SessionWriter

    path = tmp_path_factory.mktemp("detect") / "small.mcap"
    truth = marker_grid(n=8, seed=50)
    frames = []
    with SessionWriter(path, INTR, metadata={"subject": "1", "object": "ball", "grasp_type": "power", "trial": "1"}) as w:
        for i in range(4):
            shifted = truth + [2.0 * i, 0.0, 0.0]
            color, depth = make_frame(shifted, seed=60 + i)
            w.write(1_000_000_000 + i * 33_333_333, color, depth)
            frames.append(shifted)
    return path, frames


def test_detect_writes_design_columns(session, tmp_path, capsys):
    path, truth = session
    out = tmp_path / "det.parquet"
    assert main(["detect", str(path), "-o", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["frames"] == 4 and summary["colour_model"] == "learnt"
    table = pd.read_parquet(out)
    assert list(table.columns) == DETECTION_COLUMNS
    assert sorted(table["frame"].unique()) == [0, 1, 2, 3]
    for f, markers in enumerate(truth):
        rows = table[table["frame"] == f]
        uv = rows[["u", "v"]].to_numpy()
        d = np.linalg.norm(uv[None] - markers[:, None, :2], axis=2)
        assert (d.min(axis=1) < 0.5).all() and len(rows) == len(markers)
        # depth is stored as 16UC1 millimetres in the session
        np.testing.assert_allclose(np.sort(rows["depth_m"]), np.sort(markers[:, 2]), atol=0.006)
    np.testing.assert_allclose(table["z"], table["depth_m"])


def test_detect_rrd(session, tmp_path):
    from synergrasp.viz import entity_paths

    path, _ = session
    out, rrd = tmp_path / "det.parquet", tmp_path / "det.rrd"
    assert main(["detect", str(path), "-o", str(out), "--rrd", str(rrd)]) == 0
    assert {"camera/color", "camera/depth", "camera/detections", "detections"} <= {p.strip("/") for p in entity_paths(rrd)}


def test_detect_bad_input(session, tmp_path, capsys):
    path, _ = session
    out = str(tmp_path / "x.parquet")
    assert main(["detect", str(tmp_path / "missing.mcap"), "-o", out]) == 1
    assert main(["detect", str(path), "-o", out, "--diameter", "-0.01"]) == 1
    assert main(["detect", str(path), "-o", out, "--intrinsics", "525,525"]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("error:") == 3
    assert "--diameter" in err and "--intrinsics" in err
    assert not (tmp_path / "x.parquet").exists()
