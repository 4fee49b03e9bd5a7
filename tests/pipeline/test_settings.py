"""Settings objects: every one frozen, its values checked when made (one typed error naming the field)."""

from __future__ import annotations

import ast
import dataclasses
import importlib
import math
from pathlib import Path

import pytest

from synergrasp.capture.markers import DetectorSettings
from synergrasp.cli import main
from synergrasp.datasets import GeneratorSettings
from synergrasp.errors import DetectionError, RobotError, SynergraspError, SynthesisError, TrackingError
from synergrasp.estimation.tracker import TrackerSettings
from synergrasp.experiments.settings import ExperimentSettings
from synergrasp.robot import ExecuteSettings
from synergrasp.synthesis import AnnealSettings, PlannerSettings, SelectionSettings

ROOT = Path(__file__).resolve().parents[2]
STAGES = ("capture", "estimation", "database", "synthesis", "robot", "datasets", "synergrasp")


def _settings_classes():
    """Every ``*Settings`` class defined in the package's modules (found in the source, then imported)."""
    found = []
    for stage in STAGES:
        for path in sorted((ROOT / stage).rglob("*.py")):
            names = [n.name for n in ast.parse(path.read_text()).body if isinstance(n, ast.ClassDef) and n.name.endswith("Settings")]
            if names:
                parts = path.relative_to(ROOT).with_suffix("").parts
                module = ".".join(("synergrasp",) + parts[1:] if parts[0] == "synergrasp" else ("synergrasp",) + parts)
                found += [getattr(importlib.import_module(module.removesuffix(".__init__")), n) for n in names]
    return found


CLASSES = _settings_classes()


def test_the_package_has_its_settings_classes():
    assert len(CLASSES) >= 30 and {DetectorSettings, PlannerSettings, AnnealSettings, TrackerSettings} <= set(CLASSES)


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
def test_every_settings_class_is_frozen_and_its_defaults_pass_its_checks(cls):
    settings = cls()
    assert dataclasses.is_dataclass(cls) and cls.__dataclass_params__.frozen
    name = dataclasses.fields(cls)[0].name
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(settings, name, getattr(settings, name))


@pytest.mark.parametrize("make, error, match", [
    # a choice (Literal) not among its values
    (lambda: AnnealSettings(temperature="hot"), SynthesisError, r"AnnealSettings\.temperature must be one of eq5, 100, vector, got 'hot'"),
    (lambda: PlannerSettings(bounds="loose"), SynthesisError, r"PlannerSettings\.bounds must be one of reconstructed, paper, wide"),
    (lambda: TrackerSettings(process="jerk"), TrackingError, r"TrackerSettings\.process must be one of constant_velocity, random_walk"),
    (lambda: SelectionSettings(rank="best"), SynthesisError, r"SelectionSettings\.rank must be one of rules, hold, got 'best'"),
    (lambda: ExperimentSettings(bounds="wide"), SynergraspError, r"ExperimentSettings\.bounds must be one of paper, reconstructed, got 'wide'"),
    (lambda: GeneratorSettings(compression="gzip"), SynergraspError, r"GeneratorSettings\.compression must be one of lz4, zstd, none, None"),
    # positivity, NaN included (infinity is allowed: a limit switched off)
    (lambda: PlannerSettings(alpha=0.0), SynthesisError, r"PlannerSettings\.alpha must be a number > 0, got 0\.0"),
    (lambda: ExecuteSettings(rate_hz=math.nan), RobotError, r"ExecuteSettings\.rate_hz must be a number > 0, got nan"),
    (lambda: PlannerSettings(distance_m=-0.01), SynthesisError, r"PlannerSettings\.distance_m must be a number ≥ 0"),
    # ranges: a fraction, an interval, a smallest count, each element of a vector
    (lambda: DetectorSettings(mask_prob=1.5), DetectionError, r"DetectorSettings\.mask_prob must be a number in \[0, 1\], got 1\.5"),
    (lambda: DetectorSettings(depth_range_m=(2.0, 0.25)), DetectionError, r"DetectorSettings\.depth_range_m must be a pair \(low, high\)"),
    (lambda: AnnealSettings(iterations=0), SynthesisError, r"AnnealSettings\.iterations must be a number ≥ 1, got 0"),
    (lambda: SelectionSettings(max_closings=0), SynthesisError, r"SelectionSettings\.max_closings must be a number ≥ 1"),
    (lambda: ExecuteSettings(hand=dataclasses.replace(ExecuteSettings().hand, kp=(6.0, -1.0, 2.0))), RobotError,
     r"HandControlSettings\.kp must be a number ≥ 0"),
    # a wrong type is refused too, not compared
    (lambda: PlannerSettings(friction="0.5"), SynthesisError, r"PlannerSettings\.friction must be a number > 0, got '0\.5'"),
])
def test_a_bad_value_is_refused_naming_its_field(make, error, match):
    with pytest.raises(error, match=match):
        make()
    assert issubclass(error, SynergraspError)


def test_a_subclass_elsewhere_keeps_its_choices_checked():
    """The Literal fields are read in the module that declares them: this test module imports no Literal."""
    @dataclasses.dataclass(frozen=True)
    class Short(GeneratorSettings):
        hold_s: float = 0.1

    assert "Literal" not in globals() and Short(compression="zstd").hold_s == 0.1
    with pytest.raises(SynergraspError, match=r"Short\.compression must be one of lz4, zstd, none, None, got 'gzip'"):
        Short(compression="gzip")


def test_replace_checks_the_new_value_too():
    with pytest.raises(SynthesisError, match="PlannerSettings.restarts"):
        dataclasses.replace(PlannerSettings(), restarts=-1)


def test_nested_planner_settings_keep_the_plan_record_flat():
    s = PlannerSettings.flat(iterations=300, max_closings=1, seed=2)
    assert s.anneal.iterations == 300 and s.selection.max_closings == 1 and s.seed == 2
    record = s.record()
    assert "anneal" not in record and "selection" not in record
    assert record["iterations"] == 300 and record["max_closings"] == 1 and list(record)[:3] == ["iterations", "seed", "bounds"]
    with pytest.raises(TypeError):
        PlannerSettings.flat(iteration=3)


def test_the_cli_turns_a_bad_setting_into_one_line(tmp_path, capsys):
    session = tmp_path / "none.mcap"
    session.write_bytes(b"")
    assert main(["track", str(session), "-o", str(tmp_path / "t.parquet"), "--process", "jerk"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: TrackerSettings.process must be one of constant_velocity, random_walk, got 'jerk'"]
    assert main(["synthesize", "--object", "ball", "-o", str(tmp_path / "p.json"), "--temperature", "hot"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: AnnealSettings.temperature must be one of eq5, 100, vector, got 'hot'"]
    assert not (tmp_path / "p.json").exists()
