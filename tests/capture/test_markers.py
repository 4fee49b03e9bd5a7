"""Blue-marker detection on synthetic frames built here (markers drawn at known pixels and depths)."""

from __future__ import annotations

import copy

import cv2
import numpy as np
import pytest

from synergrasp.capture.camera import Intrinsics
from synergrasp.capture.markers import DETECTION_COLUMNS, Detections, DetectorSettings, MarkerDetector, detections_table
from synergrasp.errors import DetectionError

W, H = 640, 480
INTR = Intrinsics(width=W, height=H, fx=525.0, fy=525.0, cx=319.5, cy=239.5)
DIAMETER = 0.012
BLUE = (40, 75, 195)


def make_frame(markers, seed=0, *, distractor=None, gain=1.0, tint=(1.0, 1.0, 1.0), blur=0, highlights=False,
               hand_z=0.7, noise=3.0):
    """A cluttered scene: textured table, coloured clutter, a skin-coloured hand region, markers.

    markers: (N, 3) of (u px, v px, z m) disc centres; distractor: (u, v, radius px, z) of a big
    blue disc; gain / tint: a global lighting change (scale, per-channel RGB factors); blur:
    horizontal motion-blur length in px. Returns (color RGB uint8, depth float32 m).
    """
    rng = np.random.default_rng(seed)
    low = cv2.resize(rng.normal(0, 1, (12, 16, 4)).astype(np.float32), (W, H), interpolation=cv2.INTER_CUBIC)
    # texture: mostly brightness, a little chroma (wood, cloth, paper under one light)
    img = np.array([150.0, 118.0, 85.0])[None, None] + 18 * low[..., 3:] + 6 * low[..., :3]
    depth = np.full((H, W), 1.15, np.float32) + np.linspace(-0.05, 0.05, W, dtype=np.float32)[None]
    clutter = [(200, 60, 50), (60, 150, 70), (230, 210, 70), (235, 235, 235), (70, 80, 100), (90, 60, 140)]
    for i, col in enumerate(clutter):
        x, y = int(rng.uniform(0, W - 90)), int(rng.uniform(0, H - 70))
        cv2.rectangle(img, (x, y), (x + int(rng.uniform(40, 90)), y + int(rng.uniform(30, 70))), col, -1)
    hand = np.zeros((H, W), np.uint8)
    cv2.ellipse(hand, (320, 250), (170, 120), 10, 0, 360, 1, -1)
    shade = 0.85 + 0.15 * (low[..., 3:] + 1) / 2
    img = np.where(hand[..., None] > 0, np.array([212.0, 160.0, 130.0]) * shade, img)
    depth[hand > 0] = hand_z
    if distractor is not None:
        du, dv, dr, dz = distractor
        cv2.circle(img, (int(du), int(dv)), int(dr), (30, 60, 180), -1, cv2.LINE_AA)
        disc = np.zeros((H, W), np.uint8)
        cv2.circle(disc, (int(du), int(dv)), int(dr), 1, -1)
        depth[disc > 0] = dz
    for u, v, z in np.asarray(markers, dtype=float).reshape(-1, 3):
        r = INTR.fx * DIAMETER / z / 2
        centre = (int(round(u * 16)), int(round(v * 16)))
        cv2.circle(img, centre, int(round(r * 16)), BLUE, -1, cv2.LINE_AA, shift=4)
        disc = np.zeros((H, W), np.uint8)
        cv2.circle(disc, centre, int(round((r + 6) * 16)), 1, -1, shift=4)  # the skin it sits on
        depth[disc > 0] = z
        if highlights:
            cv2.circle(img, (int(round(u + r / 3)), int(round(v - r / 3))), 1, (245, 245, 250), -1)
    if blur:
        kernel = np.zeros((1, blur), np.float32)
        kernel[:] = 1.0 / blur
        img = cv2.filter2D(img.astype(np.float32), -1, kernel)
    img = img * gain * np.asarray(tint)[None, None] + rng.normal(0, noise, img.shape)
    depth = depth + rng.normal(0, 0.0012 + 0.0019 * (depth - 0.4) ** 2).astype(np.float32)
    return np.clip(img, 0, 255).astype(np.uint8), depth.astype(np.float32)


def marker_grid(n=12, seed=1, z=0.7, spread=(0.6, 0.85)):
    rng = np.random.default_rng(seed)
    pts, uv = [], []
    while len(pts) < n:
        u, v = rng.uniform(200, 440), rng.uniform(170, 330)
        if all(np.hypot(u - a, v - b) > 25 for a, b in uv):
            uv.append((u, v))
            pts.append((u, v, rng.uniform(*spread) if z is None else z))
    return np.array(pts)


def match(dets: Detections, truth: np.ndarray, tol=2.0):
    """Indices into dets of each truth marker (−1 when none within tol px)."""
    out = np.full(len(truth), -1)
    if len(dets) == 0:
        return out
    d = np.linalg.norm(dets.uv[None] - truth[:, None, :2], axis=2)
    for i in range(len(truth)):
        j = int(np.argmin(d[i]))
        if d[i, j] <= tol:
            out[i] = j
    return out


@pytest.fixture(scope="module")
def learnt():
    """A detector whose colour model was learnt from three opening frames."""
    det = MarkerDetector(INTR, DetectorSettings(marker_diameter_m=DIAMETER, adapt_rate=0.0))
    det.learn([make_frame(marker_grid(seed=s, z=None), seed=10 + s)[0] for s in range(3)])
    assert det.model.learnt
    return det


def test_known_markers_positions_and_depths(learnt):
    truth = marker_grid(n=14, seed=3, z=None)
    color, depth = make_frame(truth, seed=4)
    dets = learnt.detect(color, depth)
    idx = match(dets, truth)
    assert (idx >= 0).all()
    assert len(dets) == len(truth)
    err = np.linalg.norm(dets.uv[idx] - truth[:, :2], axis=1)
    assert err.max() < 0.3
    np.testing.assert_allclose(dets.depth_m[idx], truth[:, 2], atol=0.004)
    np.testing.assert_allclose(dets.xyz[idx], INTR.backproject(truth[:, :2], truth[:, 2]), atol=0.005)
    assert ((dets.score > 0.5) & (dets.score <= 1)).all()
    expected_area = np.pi / 4 * (INTR.fx * DIAMETER / truth[:, 2]) ** 2
    np.testing.assert_allclose(dets.area_px[idx], expected_area, rtol=0.35)


def test_prior_alone_finds_markers():
    truth = marker_grid(n=10, seed=5)
    color, depth = make_frame(truth, seed=6)
    dets = MarkerDetector(INTR).detect(color, depth)
    assert (match(dets, truth) >= 0).all() and len(dets) == len(truth)


def test_no_markers_gives_none(learnt):
    color, depth = make_frame(np.zeros((0, 3)), seed=7)
    dets = learnt.detect(color, depth)
    assert len(dets) == 0
    assert dets.uv.shape == (0, 2) and dets.xyz.shape == (0, 3)


def test_blue_distractor_rejected(learnt):
    truth = marker_grid(n=8, seed=8)
    color, depth = make_frame(truth, seed=9, distractor=(560, 400, 45, 0.9))
    dets = learnt.detect(color, depth)
    assert (match(dets, truth) >= 0).all()
    assert len(dets) == len(truth)
    assert not (np.linalg.norm(dets.uv - [560, 400], axis=1) < 60).any()


def test_depth_holes_give_2d_only(learnt):
    truth = marker_grid(n=6, seed=11)
    color, depth = make_frame(truth, seed=12)
    u, v = truth[0, :2]
    depth[int(v) - 15 : int(v) + 16, int(u) - 15 : int(u) + 16] = np.nan
    u1, v1 = truth[1, :2]
    depth[int(v1) - 4 : int(v1) + 5, int(u1) - 4 : int(u1) + 5] = np.nan  # the ring still has depth
    dets = learnt.detect(color, depth)
    idx = match(dets, truth)
    assert (idx >= 0).all()
    assert np.isnan(dets.depth_m[idx[0]]) and np.isnan(dets.xyz[idx[0]]).all()
    assert np.isfinite(dets.uv[idx[0]]).all()
    assert abs(dets.depth_m[idx[1]] - truth[1, 2]) < 0.01
    assert np.isfinite(dets.xyz[idx[2:]]).all()


def test_all_nan_depth_is_2d_only(learnt):
    truth = marker_grid(n=6, seed=13)
    color, depth = make_frame(truth, seed=14)
    for d in (np.full_like(depth, np.nan), None):
        dets = learnt.detect(color, d)
        assert (match(dets, truth) >= 0).all()
        assert np.isnan(dets.depth_m).all() and np.isnan(dets.xyz).all()


@pytest.mark.parametrize("gain,tint", [(0.55, (1.0, 1.0, 1.0)), (1.3, (1.0, 1.0, 1.0)), (0.8, (1.1, 1.0, 0.85))])
def test_lighting_change_after_learning(learnt, gain, tint):
    truth = marker_grid(n=10, seed=15)
    color, depth = make_frame(truth, seed=16, gain=gain, tint=tint)
    dets = learnt.detect(color, depth)
    assert (match(dets, truth) >= 0).all()
    assert len(dets) == len(truth)


def test_motion_blur_and_highlights(learnt):
    truth = marker_grid(n=10, seed=17)
    for kwargs in ({"blur": 7}, {"highlights": True}):
        color, depth = make_frame(truth, seed=18, **kwargs)
        dets = learnt.detect(color, depth)
        idx = match(dets, truth, tol=3.0)
        assert (idx >= 0).all(), kwargs
        assert len(dets) == len(truth), kwargs


def test_partial_occlusion(learnt):
    truth = marker_grid(n=6, seed=19)
    color, depth = make_frame(truth, seed=20)
    u, v, z = truth[0]
    r = INTR.fx * DIAMETER / z / 2
    cv2.rectangle(color, (int(u - 2 * r), int(v)), (int(u + 2 * r), int(v + 2 * r)), (212, 160, 130), -1)
    dets = learnt.detect(color, depth)
    d = np.linalg.norm(dets.uv - [u, v - 0.42 * r], axis=1)
    assert d.min() < 1.5


def test_roi_equals_full_frame_inside(learnt):
    truth = marker_grid(n=12, seed=21)
    color, depth = make_frame(truth, seed=22, distractor=(560, 400, 45, 0.9))
    full = learnt.detect(color, depth)
    roi = (257, 181, 401, 311)
    part = learnt.detect(color, depth, roi=roi)
    inside = ((full.uv[:, 0] > roi[0] + 6) & (full.uv[:, 0] < roi[2] - 6)
              & (full.uv[:, 1] > roi[1] + 6) & (full.uv[:, 1] < roi[3] - 6))
    assert inside.sum() >= 3
    assert ((part.uv[:, 0] >= roi[0] - 1) & (part.uv[:, 0] < roi[2])).all()
    assert len(part) <= inside.sum() + 2
    near = np.linalg.norm(full.uv[inside][:, None] - part.uv[None], axis=2)
    j = near.argmin(axis=1)
    np.testing.assert_allclose(part.uv[j], full.uv[inside], atol=1e-9)
    np.testing.assert_allclose(part.depth_m[j], full.depth_m[inside], atol=1e-9)
    np.testing.assert_allclose(part.score[j], full.score[inside], atol=1e-9)


def test_adaptation_follows_slow_lighting_drift():
    det = MarkerDetector(INTR, DetectorSettings(adapt_rate=0.2, adapt_every=1))
    det.learn([make_frame(marker_grid(seed=s, z=None), seed=30 + s)[0] for s in range(2)])
    truth = marker_grid(n=10, seed=23)
    for step, f in enumerate(np.linspace(1.0, 0.7, 8)):
        color, depth = make_frame(truth, seed=40 + step, gain=f, tint=(1.0 + 0.4 * (1 - f), 1.0, 1.0))
        dets = det.detect(color, depth)
        assert (match(dets, truth) >= 0).all(), step


def test_bad_input_errors(learnt):
    color, depth = make_frame(np.zeros((0, 3)), seed=24)
    with pytest.raises(DetectionError, match="uint8"):
        learnt.detect(color.astype(np.float32), depth)
    with pytest.raises(DetectionError, match="RGB"):
        learnt.detect(color[..., 0], depth)
    with pytest.raises(DetectionError, match="depth image is"):
        learnt.detect(color, depth[:-2])
    with pytest.raises(DetectionError, match="float metres"):
        learnt.detect(color, (depth * 1000).astype(np.uint16))
    with pytest.raises(DetectionError, match="intrinsics"):
        learnt.detect(color[:-2], depth[:-2])
    with pytest.raises(DetectionError, match="roi"):
        learnt.detect(color, depth, roi=(700, 0, 800, 10))
    with pytest.raises(DetectionError, match="roi"):
        learnt.detect(color, depth, roi=(1, 2))
    with pytest.raises(DetectionError, match="at least one"):
        MarkerDetector(INTR).learn([])


def test_detections_table_columns(learnt):
    truth = marker_grid(n=5, seed=25)
    frames = [learnt.detect(*make_frame(truth, seed=26)), Detections.empty(), learnt.detect(*make_frame(truth[:3], seed=27))]
    table = detections_table(frames, frames=[4, 5, 6])
    assert list(table.columns) == DETECTION_COLUMNS
    assert len(table) == 8
    assert table["frame"].tolist() == [4] * 5 + [6] * 3
    assert table["frame"].dtype == np.int64 and table["area_px"].dtype == np.int64
    assert list(detections_table([]).columns) == DETECTION_COLUMNS


def test_learning_does_not_mutate_on_empty_frames():
    det = MarkerDetector(INTR)
    prior = det.model.lut.copy()
    det.learn([make_frame(np.zeros((0, 3)), seed=28)[0]])
    assert not det.model.learnt
    np.testing.assert_array_equal(det.model.lut, prior)


def test_detector_copy_is_independent(learnt):
    other = copy.deepcopy(learnt)
    other.model.adapt(np.ones_like(other.model.fg), 0.5)
    assert not np.array_equal(other.model.lut, learnt.model.lut)


def test_marker_in_front_of_blue_object_is_separated_by_depth(learnt):
    """The hand over a blue box: colour merges marker and box, the depth gap splits them."""
    color, depth = make_frame(np.zeros((0, 3)), seed=29)
    box = (slice(150, 260), slice(420, 540))
    color[box] = (30, 60, 180)
    depth[box] = 0.95
    # the hand's edge covers the box's left part; a marker sits on it, touching the box
    color[150:260, 400:452] = (212, 160, 130)
    depth[150:260, 400:452] = 0.7
    depth[150:260, 451:454] = np.nan  # invalid depth along the silhouette, as sensors give
    u, v = 449.0, 205.0
    r = INTR.fx * DIAMETER / 0.7 / 2
    cv2.circle(color, (int(u * 16), int(v * 16)), int(r * 16), BLUE, -1, cv2.LINE_AA, shift=4)
    dets = learnt.detect(color, depth)
    assert len(dets) == 1
    assert np.linalg.norm(dets.uv[0] - [u - 0.6, v]) < 1.0  # the part over the silhouette is lost
    assert abs(dets.depth_m[0] - 0.7) < 0.01


def test_touching_markers_are_split(learnt):
    z = 0.9
    d = INTR.fx * DIAMETER / z
    truth = np.array([[300.0, 240.0, z], [300.0 + d + 0.3, 240.0, z], [300.0, 240.0 + d + 0.3, z]])
    color, depth = make_frame(truth, seed=31, hand_z=z)
    dets = learnt.detect(color, depth)
    idx = match(dets, truth, tol=1.0)
    assert (idx >= 0).all() and len(dets) == 3


def test_oblique_marker_seen_as_thin_ellipse(learnt):
    color, depth = make_frame(np.zeros((0, 3)), seed=32)
    u, v, z = 330.3, 250.6, 0.7
    r = INTR.fx * DIAMETER / z / 2
    cv2.ellipse(color, (int(u * 16), int(v * 16)), (int(r * 16), int(r * 0.3 * 16)), 35, 0, 360, BLUE, -1,
                cv2.LINE_AA, shift=4)
    dets = learnt.detect(color, depth)
    assert len(dets) == 1
    assert np.linalg.norm(dets.uv[0] - [u, v]) < 0.5


def test_blue_seen_through_a_gap_in_the_hand_is_rejected(learnt):
    """A marker-sized piece of a blue object behind the hand, framed by fingers in front."""
    color, depth = make_frame(np.zeros((0, 3)), seed=33)
    u, v = 330, 250
    r = int(INTR.fx * DIAMETER / 0.95 / 2)
    cv2.circle(color, (u, v), r, (30, 60, 180), -1)
    hole = np.zeros(depth.shape, np.uint8)
    cv2.circle(hole, (u, v), r + 1, 1, -1)
    depth[hole > 0] = 0.95  # the hand (0.7 m) all around it
    assert len(learnt.detect(color, depth)) == 0


def test_zero_depth_is_invalid_like_nan(learnt):
    truth = marker_grid(n=6, seed=34)
    color, depth = make_frame(truth, seed=35)
    holes = depth.copy()
    holes[::3] = 0.0  # every third row without depth, as 0 (a raw sensor's "no data")
    a, b = learnt.detect(color, depth), learnt.detect(color, holes)
    assert len(a) == len(b) == len(truth)
    np.testing.assert_allclose(b.uv, a.uv, atol=1e-9)
    np.testing.assert_allclose(b.depth_m, a.depth_m, atol=0.004)


def _background(seed: int, z: float = 0.7):
    """Skin-coloured hand at depth z in front of a table (no markers)."""
    return make_frame(np.zeros((0, 3)), seed=seed, hand_z=z, noise=1.0)


def test_marker_seen_edge_on_is_detected(learnt):
    # a disc seen edge-on is a line one pixel wide and one diameter long: averaging the image
    # down would wash it out, max-pooling the mask keeps it
    color, depth = _background(30)
    z = 0.7
    d = INTR.fx * DIAMETER / z
    u, v0 = 321, 250
    color[int(v0 - d / 2) : int(v0 + d / 2), u] = BLUE
    color[int(v0 - d) : int(v0 + d), u - 11 : u] = (200, 75, 30)  # an orange object beside it
    color[int(v0 - d) : int(v0 + d), u + 1 : u + 12] = (200, 75, 30)
    dets = learnt.detect(color, depth)
    near = np.linalg.norm(dets.uv - [u, v0 - 0.5], axis=1) < 1.5
    assert near.sum() == 1
    assert abs(dets.depth_m[near][0] - z) < 0.01


def test_partly_hidden_markers_end_to_end_are_split(learnt):
    # two markers along a finger's edge, each showing a thin sliver, touching end to end: one
    # streak twice a disc long with no neck, which no single disc seen at any angle can make
    color, depth = _background(31)
    z = 0.7
    d = INTR.fx * DIAMETER / z
    centres = np.array([[300.0, 250.0], [300.0 + d, 250.0]])
    color[249:252, int(300 - d / 2) : int(300 + 1.5 * d)] = BLUE
    dets = learnt.detect(color, depth)
    assert len(dets) == 2
    err = np.linalg.norm(dets.uv[np.argsort(dets.uv[:, 0])] - centres, axis=1)
    assert err.max() < 2.0


def test_markers_at_two_depths_in_front_of_blue_object(learnt):
    # a blue object behind the hand touching two markers at different depths (one finger in
    # front of another): each depth layer of the merged blob is measured on its own
    truth = np.array([[307.0, 255.0, 0.62], [314.0, 262.0, 0.68]])
    color, depth = make_frame(truth, seed=32)
    yy, xx = np.mgrid[0:H, 0:W]
    radius = INTR.fx * DIAMETER / truth[:, 2] / 2
    on_marker = np.any([np.hypot(xx - u, yy - v) <= r for (u, v, _), r in zip(truth, radius)], axis=0)
    for (u, v, z), r in sorted(zip(truth, radius), key=lambda m: -m[0][2]):  # the nearer in front
        depth[np.hypot(xx - u, yy - v) <= r + 1] = z
    behind = (np.hypot(xx - 330, yy - 300) <= 40) & ~on_marker
    color[behind] = (30, 60, 180)
    depth[behind] = 0.9
    dets = learnt.detect(color, depth)
    idx = match(dets, truth)
    assert (idx >= 0).all()
    np.testing.assert_allclose(dets.depth_m[idx], truth[:, 2], atol=0.01)


def test_speck_of_an_almost_hidden_marker_alone_is_kept_beside_a_marker_is_not(learnt):
    # two pixels of a marker whose centre still shows past an occluding finger are a detection;
    # two pixels cut off a detected marker by an occluding edge are a fragment of it
    color, depth = _background(31)
    z = 0.7
    d = INTR.fx * DIAMETER / z
    color[200, 300:302] = BLUE
    u, v = 380.0, 260.0
    cv2.circle(color, (int(u), int(v)), int(d / 2), BLUE, -1)
    color[int(v), int(u + d / 2) + 2 : int(u + d / 2) + 4] = BLUE
    dets = learnt.detect(color, depth)
    assert np.linalg.norm(dets.uv - [300.5, 200.0], axis=1).min() < 0.5
    near = np.linalg.norm(dets.uv - [u, v], axis=1) < d
    assert near.sum() == 1
    assert np.linalg.norm(dets.uv[near][0] - [u, v]) < 1.0


@pytest.mark.parametrize("overlap", [0.3, 0.45])
def test_overlapping_markers_are_detected_as_two(learnt, overlap):
    """Two discs overlapping by ``overlap`` of a diameter (a fingertip over its DIP): one blob
    without a neck, longer than any one marker; cut in two, each centroid within 1.5 px."""
    z = 0.7
    d = INTR.fx * DIAMETER / z
    angle = 0.6
    step = (1.0 - overlap) * d * np.array([np.cos(angle), np.sin(angle)])
    truth = np.array([[300.0, 240.0, z], [300.0 + step[0], 240.0 + step[1], z], [380.0, 300.0, z]])
    color, depth = make_frame(truth, seed=33)
    dets = copy.deepcopy(learnt).detect(color, depth)
    idx = match(dets, truth, tol=1.5)
    assert (idx >= 0).all() and len(set(idx)) == 3 and len(dets) == 3


def test_marker_size_is_learnt_from_clear_detections():
    """Markers smaller than the setting: their size comes from the session's own detections, and
    two of them overlapping are told from one large disc."""
    det = MarkerDetector(INTR, DetectorSettings(marker_diameter_m=0.016, adapt_rate=0.0))
    frames = [make_frame(marker_grid(seed=s), seed=40 + s) for s in range(4)]
    det.learn([c for c, _ in frames])
    for color, depth in frames:
        det.detect(color, depth)
    # as the detector measures a disc's length: its anti-aliased rim adds about a pixel
    assert det.marker_diameter_m == pytest.approx(DIAMETER + 0.7 / INTR.fx, rel=0.06)
    z = 0.7
    d = INTR.fx * DIAMETER / z
    truth = np.array([[300.0, 240.0, z], [300.0 + 0.6 * d, 240.0, z]])
    dets = det.detect(*make_frame(truth, seed=44))
    idx = match(dets, truth, tol=1.5)
    assert (idx >= 0).all() and len(set(idx)) == 2 and len(dets) == 2
