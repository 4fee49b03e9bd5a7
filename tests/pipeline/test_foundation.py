"""The shared conventions: rotations, the synergies file, atomic writes, the CLI's error contract."""

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from synergrasp.atomic import write_json
from synergrasp.cli import main
from synergrasp.errors import FormatError
from synergrasp.rotations import matrix_to_rpy, mean_rpy, pose_matrix, rotvec_to_matrix, rpy_to_matrix
from synergrasp.synergies import Synergies

angles = st.floats(-3.0, 3.0)


@given(angles, st.floats(-1.5, 1.5), angles)
@settings(max_examples=50, deadline=None)
def test_rpy_is_rz_ry_rx_and_round_trips(roll, pitch, yaw):
    def rx(a):
        return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])

    def ry(a):
        return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])

    def rz(a):
        return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])

    expected = rz(yaw) @ ry(pitch) @ rx(roll)
    np.testing.assert_allclose(rpy_to_matrix([roll, pitch, yaw]), expected, atol=1e-12)
    np.testing.assert_allclose(rpy_to_matrix(matrix_to_rpy(expected)), expected, atol=1e-9)


@given(st.lists(st.floats(-4.0, 4.0), min_size=3, max_size=3), st.sampled_from([1.0, 1e-5, 1e-9, 0.0]))
@settings(max_examples=60, deadline=None)
def test_rotvec_to_matrix_matches_scipy(v, scale):
    v = np.asarray(v) * scale
    np.testing.assert_allclose(rotvec_to_matrix(v), Rotation.from_rotvec(v).as_matrix(), atol=1e-12)
    batch = np.stack([v, 0.5 * v, -v])
    np.testing.assert_allclose(rotvec_to_matrix(batch), Rotation.from_rotvec(batch).as_matrix(), atol=1e-12)


def test_pose_matrix_and_rotation_mean():
    t = pose_matrix([1.0, 2.0, 3.0], [0.0, 0.0, np.pi / 2])
    np.testing.assert_allclose(t @ [1, 0, 0, 1], [1, 3, 3, 1], atol=1e-12)
    # Angle-by-angle averaging of yaw ±179° gives 0°; the rotation mean gives 180°.
    m = mean_rpy(np.deg2rad([[0, 0, 179], [0, 0, -179]]))
    assert abs(abs(m[2]) - np.pi) < 1e-6


def _synergies(**over):
    eg = np.eye(15)[:2]
    kw = dict(
        hand="dlr_hit_hand_ii", joint_names=[f"j{i}" for i in range(15)], mean=np.zeros(15), eigengrasps=eg,
        explained_variance_ratio=[0.6, 0.2], amplitude_limits=[[-2, 2], [-2, 2]], wrist_rpy_start=[0, 0, 0],
        source={"kind": "test"},
    )
    kw.update(over)
    return Synergies(**kw)


def test_synergies_round_trip(tmp_path):
    s = _synergies()
    s.save(tmp_path / "s.json")
    back = Synergies.load(tmp_path / "s.json")
    np.testing.assert_array_equal(back.eigengrasps, s.eigengrasps)
    assert back.source == {"kind": "test"}
    np.testing.assert_allclose(back.posture([1.0, 0.5])[:2], [1.0, 0.5])


@pytest.mark.parametrize(
    "over, message",
    [
        ({"eigengrasps": 2 * np.eye(15)[:2]}, "unit vectors"),
        ({"mean": np.zeros(14)}, "mean"),
        ({"amplitude_limits": [[2, -2], [-2, 2]]}, "lower > upper"),
        ({"wrist_rpy_start": [0, np.nan, 0]}, "non-finite"),
    ],
)
def test_synergies_rejects_malformed(over, message):
    with pytest.raises(FormatError, match=message):
        _synergies(**over)


def test_synergies_load_errors(tmp_path):
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(FormatError, match="not JSON"):
        Synergies.load(tmp_path / "bad.json")
    (tmp_path / "other.json").write_text(json.dumps({"format": "something/1"}))
    with pytest.raises(FormatError, match="not a synergies file"):
        Synergies.load(tmp_path / "other.json")


def test_atomic_write_keeps_old_file_on_failure(tmp_path):
    target = tmp_path / "x.json"
    write_json(target, {"a": 1})
    with pytest.raises(ValueError):
        write_json(target, {"a": float("nan")})
    assert json.loads(target.read_text()) == {"a": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["x.json"]


def test_cli_bad_input_is_one_line(capsys):
    assert main(["bench", "nonsense"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error:")
    assert main(["--help"]) == 0
