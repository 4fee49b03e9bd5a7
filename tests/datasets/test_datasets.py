"""The synthetic session generator: determinism, truth against pixels, the calibration hold."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from synergrasp.capture.session import open_session
from synergrasp.datasets.generator import GeneratorSettings, SessionSpec, generate_session, study_specs
from synergrasp.datasets.handskin import skin
from synergrasp.datasets.render import _hand_box
from synergrasp.datasets.sensor import SensorModel
from synergrasp.datasets.truth import read_truth
from synergrasp.errors import SynergraspError
from synergrasp.estimation.handmodel import FINGER_MARKERS, HandGeometry, markers_in_camera
from synergrasp.rotations import matrix_to_rpy, pose_matrix

#: Short sessions on a half-size image keep these tests fast (45 frames).
SMALL = GeneratorSettings(width=320, height=240, calibration_s=1.0, reach_s=0.3, close_s=0.1, hold_s=0.1)
SPEC = SessionSpec(subject=2, object="ball", grasp_type="power", trial=1, seed=42)


def is_blue(rgb: np.ndarray) -> np.ndarray:
    """The markers' paper: blue well above red and green (rgb (..., 3) uint8)."""
    r, g, b = (rgb[..., i].astype(int) for i in range(3))
    return (b > r + 50) & (b > g + 30)


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    out = tmp_path_factory.mktemp("gen")
    generated = generate_session(SPEC, out, SMALL)
    with open_session(generated.mcap) as reader:
        frames = list(reader.frames())
        meta = dict(reader.metadata)
        k = reader.intrinsics
    return generated, frames, meta, k, read_truth(generated.truth)


def test_session_has_the_frames_metadata_and_truth_columns(session):
    generated, frames, meta, k, truth = session
    assert generated.name == "s02_ball_power_t01"
    assert len(frames) == SMALL.frames == len(truth.table) == 45
    assert (k.width, k.height) == (320, 240) and k.fx == pytest.approx(570.3 / 2)
    assert {meta[key] for key in ("subject", "object", "grasp_type", "trial")} == {"2", "ball", "power", "1"}
    np.testing.assert_allclose(truth.table["t"], [f.t for f in frames], atol=1e-6)
    assert truth.meta["object"] == "ball" and 0.85 <= truth.meta["hand_scale"] <= 1.15
    assert np.array(truth.meta["task_from_camera"]).shape == (4, 4)


def test_same_spec_gives_the_same_bytes_and_another_seed_does_not(session, tmp_path):
    generated = session[0]
    again = generate_session(SPEC, tmp_path / "a", SMALL)
    assert again.mcap.read_bytes() == generated.mcap.read_bytes()
    assert again.truth.read_bytes() == generated.truth.read_bytes()
    other = generate_session(replace(SPEC, seed=43), tmp_path / "b", SMALL)
    assert other.mcap.read_bytes() != generated.mcap.read_bytes()


def _nearest_blue(color: np.ndarray, u: float, v: float, radius_px: float) -> tuple[int, int] | None:
    """The blue pixel nearest (u, v) within radius_px (a partly covered marker shows off-centre)."""
    r = int(np.ceil(radius_px)) + 1
    v0, u0 = max(int(round(v)) - r, 0), max(int(round(u)) - r, 0)
    window = is_blue(color[v0:int(round(v)) + r + 1, u0:int(round(u)) + r + 1])
    vs, us = np.nonzero(window)
    if len(vs) == 0:
        return None
    d = (vs + v0 - v) ** 2 + (us + u0 - u) ** 2
    best = np.argmin(d)
    return (int(us[best] + u0), int(vs[best] + v0)) if d[best] <= (radius_px + 1) ** 2 else None


def test_every_visible_marker_is_blue_in_the_image_and_its_depth_fits_the_noise_model(session):
    _, frames, _, k, truth = session
    xyz, visible = truth.markers()
    sensor = SensorModel()
    radius = SMALL.skin.marker_radius
    assert visible[:30].mean() > 0.9  # the flat calibration hand shows nearly all its markers
    checked_depth = 0
    for f in frames:
        for m in np.nonzero(visible[f.index])[0]:
            p = xyz[f.index, m]
            u, v = k.project(p)
            pixel = _nearest_blue(f.color, u, v, k.fx * radius / p[2])
            assert pixel is not None, f"frame {f.index}: visible marker {m} shows no blue within its disc"
            z_img = f.depth[pixel[1], pixel[0]]
            # 4σ of the axial noise, one disparity step, the 1 mm of 16UC1, and a tilted disc's slope.
            tol = 4 * sensor.sigma(p[2]) + sensor.quantisation_step(p[2], k.fx) + 0.001 + 0.004
            if np.isfinite(z_img):
                assert abs(z_img - p[2]) <= tol, f"frame {f.index}: marker {m} depth disagrees"
                checked_depth += 1
    assert checked_depth > 0.8 * visible.sum()


def test_hidden_markers_are_not_painted_in_the_calibration_frames(session):
    """Markers visible in the truth cover their pixel; blue pixels belong to markers or the distractor."""
    _, frames, _, k, truth = session
    xyz, visible = truth.markers()
    f = frames[0]
    blue = is_blue(f.color)
    uv = k.project(xyz[0])
    near_marker = np.zeros_like(blue)
    for u, v in uv:
        near_marker[max(int(v) - 6, 0):int(v) + 7, max(int(u) - 6, 0):int(u) + 7] = True
    # the hand region outside the marker neighbourhoods has no blue
    hand = np.zeros_like(blue)
    u0, v0 = np.floor(uv.min(0)).astype(int) - 5
    u1, v1 = np.ceil(uv.max(0)).astype(int) + 5
    hand[max(v0, 0):v1, max(u0, 0):u1] = True
    assert blue[near_marker].sum() > 21  # markers are painted
    assert (blue & hand & ~near_marker).sum() < 0.02 * hand.sum()


def test_calibration_posture_is_held_for_at_least_a_second_in_the_task_frame(session):
    _, _, _, _, truth = session
    table = truth.table
    calib = table[table["t"] < 1.0 - 1e-9]
    assert len(calib) >= 30
    states = truth.states()[: len(calib)]
    np.testing.assert_array_equal(states[:, 6:], 0.0)
    np.testing.assert_allclose(states[:, :6] - states[0, :6], 0.0, atol=1e-12)
    # in the task frame the calibration hand is rpy (−90°, 0, 0) above the origin
    hand_task = truth.task_from_camera @ pose_matrix(states[0, :3], states[0, 3:6])
    np.testing.assert_allclose(matrix_to_rpy(hand_task[:3, :3]), [-np.pi / 2, 0, 0], atol=1e-9)
    np.testing.assert_allclose(hand_task[:2, 3], 0.0, atol=1e-9)
    assert 0.0 < hand_task[2, 3] < 0.04
    # after the calibration the hand moves and ends in a flexed grasp
    assert np.abs(truth.states()[-1, 6:]).max() > 0.3


def test_truth_markers_follow_the_hand_model_of_the_truth_state(session):
    _, _, _, _, truth = session
    geometry = HandGeometry.reference().scaled(truth.meta["hand_scale"])
    xyz, _ = truth.markers()
    np.testing.assert_allclose(markers_in_camera(truth.states(), geometry), xyz, atol=1e-9)


def test_marker_dropout_and_a_hidden_finger_remove_markers(tmp_path, session):
    spec = replace(SPEC, marker_dropout=0.3, hidden_finger="index")
    truth = read_truth(generate_session(spec, tmp_path, SMALL).truth)
    _, visible = truth.markers()
    base_visible = session[4].markers()[1]
    assert visible.mean() < 0.85 * base_visible.mean()
    hidden = truth.meta["hidden_finger"]
    t = truth.table["t"].to_numpy()
    window = (t >= hidden["start_s"]) & (t < hidden["end_s"])
    assert window.sum() >= 14  # 0.5 s at 30 fps
    assert not visible[np.ix_(window, FINGER_MARKERS["index"])].any()


def test_bad_specs_are_clear_errors(tmp_path):
    with pytest.raises(SynergraspError, match="unknown object"):
        generate_session(replace(SPEC, object="teapot"), tmp_path, SMALL)
    with pytest.raises(SynergraspError, match="grasp type"):
        generate_session(replace(SPEC, grasp_type="hook"), tmp_path, SMALL)
    with pytest.raises(SynergraspError, match="finger"):
        generate_session(replace(SPEC, hidden_finger="sixth"), tmp_path, SMALL)
    with pytest.raises(SynergraspError, match="1 s"):
        generate_session(SPEC, tmp_path, replace(SMALL, calibration_s=0.5))
    assert not list(tmp_path.iterdir())


def test_study_specs_cover_the_study_with_spread_hand_sizes():
    specs = study_specs(3, ["ball", "cylinder"], ["power", "tridigital", "lateral"], 2, seed=5)
    assert len(specs) == 3 * 2 * 3 * 2
    assert len({s.name for s in specs}) == len(specs) and len({s.seed for s in specs}) == len(specs)
    scales = sorted({s.hand_scale for s in specs})
    assert len(scales) == 3 and 0.85 <= scales[0] < 0.95 and 1.05 < scales[-1] <= 1.15
    assert study_specs(3, ["ball", "cylinder"], ["power", "tridigital", "lateral"], 2, seed=5) == specs
    with pytest.raises(SynergraspError):
        study_specs(0, ["ball"], ["power"], 1, 0)
    with pytest.raises(SynergraspError, match="unknown object"):
        study_specs(1, ["ball", "teapot"], ["power"], 1, 0)


def test_motion_blur_touches_only_the_moving_hand(session, tmp_path):
    """Without blur the calibration frames are the same pixels; during the reach only the hand differs."""
    _, frames, _, k, truth = session
    sharp = generate_session(SPEC, tmp_path, replace(SMALL, exposure_s=0.0))
    with open_session(sharp.mcap) as reader:
        still = list(reader.frames())
    t = truth.table["t"].to_numpy()
    for a, b in zip(frames, still):
        np.testing.assert_array_equal(a.depth, b.depth)
        if t[a.index] < 1.0:
            np.testing.assert_array_equal(a.color, b.color)
    moving = [i for i in range(len(t)) if 1.05 < t[i] < 1.3]
    differ = [np.any(frames[i].color != still[i].color, axis=-1) for i in moving]
    assert all(d.any() for d in differ)
    scale = truth.meta["hand_scale"]
    geometry, dims = HandGeometry.reference().scaled(scale), SMALL.skin.scaled(scale)
    states = truth.states()
    for i, d in zip(moving, differ):
        hand = np.zeros_like(d)
        for j in (i - 1, i):  # the skin over the exposure, within a frame's motion
            prim = skin(states[j, 6:], geometry, dims).transformed(pose_matrix(states[j, :3], states[j, 3:6]))
            hand[_hand_box(prim.capsules, prim.radii, k.fx, k.fy, k.cx, k.cy, k.width, k.height)] = True
        assert not (d & ~hand).any()
