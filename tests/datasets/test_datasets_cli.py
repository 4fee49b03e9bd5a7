"""``synergrasp datasets synth``: one session per subject × object × grasp × trial, with metadata."""

from __future__ import annotations

import json
from dataclasses import dataclass

import pytest

from synergrasp.capture.session import open_session
from synergrasp.cli import main
from synergrasp.datasets import generator
from synergrasp.datasets.truth import read_truth


@pytest.fixture
def short_sessions(monkeypatch):
    """The CLI's default settings, shortened and on a small image so the test stays quick."""

    @dataclass(frozen=True)
    class Short(generator.GeneratorSettings):
        width: int = 160
        height: int = 120
        calibration_s: float = 1.0
        reach_s: float = 0.2
        close_s: float = 0.1
        hold_s: float = 0.1

    monkeypatch.setattr(generator, "GeneratorSettings", Short)
    return Short()


def test_synth_writes_every_combination_with_metadata(tmp_path, capsys, short_sessions):
    args = ["datasets", "synth", "--out", str(tmp_path), "--subjects", "2", "--objects", "ball,cylinder",
            "--grasps", "power,lateral", "--trials", "1", "--seed", "3", "--json"]
    assert main(args) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["sessions"] == 2 * 2 * 2 * 1
    assert summary["frames"] == 8 * short_sessions.frames
    mcaps = sorted(tmp_path.glob("*.mcap"))
    assert len(mcaps) == 8 and len(list(tmp_path.glob("*.truth.parquet"))) == 8
    seen = set()
    for path in mcaps:
        with open_session(path) as session:
            meta = session.metadata
            assert session.frame_count == short_sessions.frames
        seen.add((meta["subject"], meta["object"], meta["grasp_type"], meta["trial"]))
        truth = read_truth(path.with_name(path.name.replace(".mcap", ".truth.parquet")))
        assert truth.meta["object"] == meta["object"] and truth.meta["subject"] == meta["subject"]
    assert seen == {(s, o, g, "1") for s in ("1", "2") for o in ("ball", "cylinder") for g in ("power", "lateral")}


def test_synth_bad_input_is_one_line_error(tmp_path, capsys):
    assert main(["datasets", "synth", "--out", str(tmp_path), "--objects", "teapot"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "teapot" in err and len(err.splitlines()) == 1
    assert main(["datasets", "synth", "--out", str(tmp_path), "--grasps", "power,hook"]) == 1
    assert "hook" in capsys.readouterr().err
    assert not list(tmp_path.glob("*.mcap"))
