"""The UKF hand tracker on synthetic detections with known truth (helpers in test_estimation.py)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from synergrasp.estimation.handmodel import HandGeometry
from synergrasp.estimation.tracker import CALIBRATING, LOST, TRACKING, HandTracker, TrackerSettings
from test_estimation import CAM, DISTRACTOR, GRASP, calibrated, detections, motion, true_markers


def run(tracker, dets):
    for uv, xyz, _ in dets:
        tracker.step(uv, xyz)
    return tracker


def edited_session(rng, frames, edit, n_hold=40):
    """Calibration, true rotations and detections of a reach and hold (reference hand) whose
    detections on ``frames`` are replaced by edit(uv, xyz, labels)."""
    g = HandGeometry.reference()
    cal = calibrated(g, rng)
    pos, rot, q = motion(n_cal=30, n_reach=20, n_hold=n_hold)
    dets = detections(true_markers(pos, rot, q, g), rng)
    for k in frames:
        dets[k] = edit(*dets[k])
    return cal, rot, dets


def rmse_deg(a, b):
    return float(np.degrees(np.sqrt(((a - b) ** 2).mean())))


def test_filter_converges_to_the_truth_on_noiseless_data(rng):
    g = HandGeometry.reference()
    cal = calibrated(g, rng)
    q_true = np.array([0.3, 0.1, 0.2, 0.0, 0.3, 0.5, 0.05, 0.6, 0.4, 0.0, 0.5, 0.5, 0.0, 0.5, 0.4, -0.05, 0.6])
    pos, rot, _ = motion(n_cal=40, n_reach=1, n_hold=0)
    truth = true_markers(pos[:40], rot[:40], np.tile(q_true, (40, 1)), g)
    tracker = HandTracker(cal, CAM, 1 / 30, 40, TrackerSettings(), initial_joints=q_true + 0.08)
    run(tracker, detections(truth, rng, noise=False))
    assert rmse_deg(tracker.joints[-1], q_true) < 0.3
    assert np.linalg.norm(tracker.position[-1] - pos[-1]) < 5e-4
    assert Rotation.from_matrix(tracker.rotation[-1].T @ rot[-1]).magnitude() < np.radians(0.3)
    assert tracker.residual[-1] < 5e-4


def test_tracks_a_reach_with_noise_dropouts_2d_detections_and_a_distractor(rng):
    for scale in (0.85, 1.15):
        g = HandGeometry.reference().scaled(scale)
        cal = calibrated(g, rng)
        pos, rot, q = motion()
        dets = detections(true_markers(pos, rot, q, g), rng, dropout=0.2, two_d=0.1, distractor=DISTRACTOR)
        tracker = run(HandTracker(cal, CAM, 1 / 30, len(dets), TrackerSettings()), dets)
        after = slice(cal.frame_end, None)
        assert (tracker.status[: cal.frame_end] == CALIBRATING).all()
        assert (tracker.status[after] == TRACKING).all()
        assert rmse_deg(tracker.joints[after], q[after]) < 3.0
        assert np.sqrt(((tracker.position[after] - pos[after]) ** 2).sum(axis=1).mean()) < 0.003
        assert tracker.detected.max() <= 21
        # the identities behind the fit: permuted detections went to their own markers, clutter to none
        pairs = [(m, lab[row]) for (_, _, lab), rows in zip(dets, tracker.assignment) for m, row in enumerate(rows) if row >= 0]
        right = sum(m == label for m, label in pairs)
        assert right >= 0.99 * len(pairs) and len(pairs) > 0.7 * 21 * len(dets)


def test_missing_markers_nans_and_empty_frames_are_handled(rng):
    g = HandGeometry.reference()
    cal = calibrated(g, rng)
    pos, rot, q = motion(n_cal=30, n_reach=40, n_hold=40)
    dets = detections(true_markers(pos, rot, q, g), rng, dropout=0.3, distractor=DISTRACTOR)
    # a hidden finger for 15 frames, NaN garbage rows, and 6 frames with nothing at all
    for k in range(40, 55):
        uv, xyz, lab = dets[k]
        keep = ~np.isin(lab, [5, 6, 7, 8])
        dets[k] = (uv[keep], xyz[keep], lab[keep])
    for k in range(55, 60):
        uv, xyz, lab = dets[k]
        dets[k] = (np.vstack([uv, [np.nan, np.nan]]), np.vstack([xyz, [np.nan] * 3]), np.append(lab, -1))
    for k in range(75, 81):
        dets[k] = (np.zeros((0, 2)), np.zeros((0, 3)), np.zeros(0, int))
    tracker = run(HandTracker(cal, CAM, 1 / 30, len(dets), TrackerSettings()), dets)
    assert np.isfinite(tracker.joints).all() and np.isfinite(tracker.position).all()
    assert (tracker.status[75:81] != CALIBRATING).all()
    assert (tracker.status[85:] == TRACKING).all()  # back after the blackout
    # away from the hidden finger and the blackout (where joints cannot be observed) it is accurate
    ok = tracker.status == TRACKING
    ok[40:56] = ok[75:90] = False
    assert rmse_deg(tracker.joints[ok], q[ok]) < 3.0


def test_forced_divergence_is_detected_and_recovered(rng):
    g = HandGeometry.reference()
    cal = calibrated(g, rng)
    pos, rot, q = motion(n_cal=30, n_reach=40, n_hold=40)
    dets = detections(true_markers(pos, rot, q, g), rng, distractor=DISTRACTOR)
    tracker = HandTracker(cal, CAM, 1 / 30, len(dets), TrackerSettings())
    for k, (uv, xyz, _) in enumerate(dets):
        if k == 80:  # knock the estimate off the hand: 12 cm and 70° away
            tracker.ukf.x[:3] += [0.10, -0.06, 0.03]
            tracker.reference = tracker.reference @ Rotation.from_rotvec([0.0, 0.3, 1.2]).as_matrix()
        tracker.step(uv, xyz)
    assert (tracker.status[:80] != LOST).all()
    lost = np.flatnonzero(tracker.status == LOST)
    assert len(lost) > 0 and lost[0] <= 90  # noticed within a few frames, not drifting silently
    assert (tracker.status[100:] == TRACKING).all()  # re-acquired
    assert rmse_deg(tracker.joints[100:], q[100:]) < 3.0
    assert np.abs(tracker.position[100:] - pos[100:]).max() < 0.005


def test_random_walk_process_model_tracks_too(rng):
    g = HandGeometry.reference()
    cal = calibrated(g, rng)
    pos, rot, q = motion()
    dets = detections(true_markers(pos, rot, q, g), rng, dropout=0.1)
    tracker = run(HandTracker(cal, CAM, 1 / 30, len(dets), TrackerSettings(process="random_walk")), dets)
    after = slice(cal.frame_end, None)
    assert rmse_deg(tracker.joints[after], q[after]) < 3.0


def test_track_cli_writes_the_design_columns(tmp_path):
    import pandas as pd

    from synergrasp.cli import main
    from synergrasp.datasets.generator import GeneratorSettings, SessionSpec, generate_session
    from synergrasp.estimation.pipeline import TRAJECTORY_COLUMNS
    from synergrasp.viz import entity_paths

    settings = GeneratorSettings(calibration_s=1.0, reach_s=0.7, close_s=0.3, hold_s=0.6, compression="lz4")
    gen = generate_session(SessionSpec(2, "cylinder", "power", 1, seed=5, hand_scale=0.9), tmp_path, settings)
    out, rrd = tmp_path / "traj.parquet", tmp_path / "track.rrd"
    assert main(["track", str(gen.mcap), "-o", str(out), "--rrd", str(rrd), "--json"]) == 0
    traj = pd.read_parquet(out)
    truth = pd.read_parquet(gen.truth)
    assert list(traj.columns) == TRAJECTORY_COLUMNS
    assert len(traj) == len(truth) and traj["frame"].tolist() == list(range(len(truth)))
    assert set(traj["status"]) <= {"calibrating", "tracking", "lost"}
    assert traj["status"].iloc[0] == "calibrating" and (traj["status"].iloc[-10:] == "tracking").all()
    ok = traj["status"] == "tracking"
    err = traj.loc[ok, ["wrist_x", "wrist_y", "wrist_z"]].to_numpy() - truth.loc[ok, ["wrist_x", "wrist_y", "wrist_z"]].to_numpy()
    assert np.sqrt((err**2).sum(axis=1).mean()) < 0.01
    assert {"/camera/color", "/camera/depth", "/camera/detections", "/hand/skeleton"} <= entity_paths(rrd)
    # JPEG colour and 16-bit depth at 6 Hz: about 3 MB a second of 640×480 at 30 fps (was 35)
    assert rrd.stat().st_size < 15e6 * len(truth) / 120


def test_track_cli_bad_input_is_one_line(tmp_path, capsys):
    from synergrasp.cli import main

    bad = tmp_path / "nothing.mcap"
    bad.write_bytes(b"not an mcap")
    assert main(["track", str(bad), "-o", str(tmp_path / "t.parquet")]) == 1
    assert main(["track", str(tmp_path / "missing.mcap"), "-o", str(tmp_path / "t.parquet")]) == 1
    assert not (tmp_path / "t.parquet").exists()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("error:") for line in err)


def test_partly_hidden_markers_keep_their_depth_and_get_a_centroid_uncertainty():
    from types import SimpleNamespace

    from synergrasp.estimation.pipeline import _measurement

    # the session's markers are 8 mm (the detector measured them), not the settings' 12 mm
    detector = SimpleNamespace(intrinsics=CAM, marker_diameter_m=0.008, settings=SimpleNamespace(marker_diameter_m=0.012))
    full = np.pi / 4 * (525.0 * 0.008 / 0.7) ** 2  # a whole 8 mm marker's area at 0.7 m (px)
    det = SimpleNamespace(xyz=np.array([[0.0, 0.0, 0.7], [0.01, 0.0, 0.7], [0.02, 0.0, 0.7], [np.nan] * 3]),
                          depth_m=np.array([0.7, 0.7, 0.7, np.nan]), area_px=np.array([full, 0.1 * full, 0.3 * full, 3.0]))
    out, area, sigma = _measurement(det, detector, 0.2)
    np.testing.assert_array_equal(out[:3], det.xyz[:3])  # depth kept, partly hidden or not
    np.testing.assert_allclose(area[:3], [1.0, 0.1, 0.3])  # in whole markers at their depth
    assert np.isnan(area[3])
    assert np.isnan(out[3]).all()
    # the centroid of 10 % of a disc may lie most of a radius from the disc's centre; 30 % of an
    # 8 mm disc is whole enough (it would be 13 % of a 12 mm one)
    radius = 0.5 * 525.0 * 0.008 / 0.7
    assert sigma[1] == pytest.approx(0.9 * radius)
    assert sigma[0] == sigma[2] == sigma[3] == 0.0


def test_a_hand_seen_only_by_partly_hidden_markers_keeps_its_depth(rng):
    """Twenty frames in which every detection is a partly hidden marker (its depth 5 ± 5 mm in front
    of the marker, the occluder's edge in it; its centroid uncertain by 2 px): taken loosely in 3-D
    they hold the hand's depth, so it stays tracked within a centimetre. Taken in 2-D only, as
    before, the depth drifts and the hand is lost."""
    g = HandGeometry.reference()
    cal = calibrated(g, rng)
    pos, rot, q = motion(n_cal=30, n_reach=20, n_hold=40)
    truth = true_markers(pos, rot, q, g)
    dets = detections(truth, rng)

    def track(with_depth: bool):
        tracker = HandTracker(cal, CAM, 1 / 30, len(dets), TrackerSettings())
        for k, (uv, xyz, _) in enumerate(dets):
            sigma = np.zeros(len(uv))
            if 50 <= k < 70:
                ray = xyz / np.linalg.norm(xyz, axis=1, keepdims=True)
                xyz = xyz - ray * (0.005 + 0.005 * np.random.default_rng(k).standard_normal((len(xyz), 1)))
                xyz = xyz if with_depth else np.full_like(xyz, np.nan)
                sigma[:] = 2.0
            tracker.step(uv, xyz, sigma)
        return tracker

    held = track(with_depth=True)
    assert (held.status[cal.frame_end:] == TRACKING).all()
    assert np.linalg.norm(held.position[50:70] - pos[50:70], axis=1).max() < 0.01
    assert (track(with_depth=False).status[53:70] == LOST).all()


def test_a_second_fragment_of_a_seen_marker_does_not_hold_a_hidden_finger(rng):
    # middle PIP, DIP and tip hidden (their predictions spread wide); a 2-D sliver of the index PIP
    # marker, beside its whole blob, falls inside the hidden middle PIP's gate (no curl prior: seen from the side)
    g = HandGeometry.reference()
    cal = calibrated(g, rng)
    q = GRASP * 0.3
    pos, rot, _ = motion(n_cal=45, n_reach=1, n_hold=0)
    truth = true_markers(pos[:45], rot[:45], np.tile(q, (45, 1)), g)

    def fragment_went_to_the_middle_pip(settings):
        tracker = HandTracker(cal, CAM, 1 / 30, 45, settings, initial_joints=q)
        for k, m in enumerate(truth):
            seen = np.setdiff1d(np.arange(21), [10, 11, 12]) if k >= 20 else np.arange(21)
            uv, xyz = CAM.project(m[seen]), m[seen]
            if k == 44:
                a, b = CAM.project(m[[6, 10]])
                uv = np.vstack([uv, a + 2.0 * (b - a) / np.linalg.norm(b - a)])
                xyz = np.vstack([xyz, np.full(3, np.nan)])
            tracker.step(uv, xyz)
        return tracker.assignment[44, 10] == len(seen), rmse_deg(tracker.joints[44, 8:11], q[8:11])

    # the synergy prior off: the hidden finger then keeps its estimate, so only the fragment moves it
    went, error = fragment_went_to_the_middle_pip(TrackerSettings(ambiguity_nll=np.inf, curl_view_cos=1.01, synergy_prior=False))
    assert went and error > 5.0  # the failure without the rule
    went, error = fragment_went_to_the_middle_pip(TrackerSettings(curl_view_cos=1.01, synergy_prior=False))
    assert not went and error < 1.0


def test_a_partly_hidden_thumb_mcp_marker_does_not_pull_its_abduction(rng):
    # the thumb MCP marker partly hidden: a 2-D centroid biased 3 px towards its visible side;
    # declared partial (centroid uncertainty ~ its radius) its bias no longer drives the abduction
    g = HandGeometry.reference()
    cal = calibrated(g, rng)
    q = GRASP * 0.3
    q[3] = 0.0  # thumb MCP abduction
    pos, rot, _ = motion(n_cal=60, n_reach=1, n_hold=0)
    truth = true_markers(pos[:60], rot[:60], np.tile(q, (60, 1)), g)

    def thumb_abduction(partial_sigma):
        tracker = HandTracker(cal, CAM, 1 / 30, 60, TrackerSettings(), initial_joints=q)
        for k, m in enumerate(truth):
            uv, xyz = CAM.project(m), m.copy()
            sigma = np.zeros(21)
            if k >= 10:
                uv[2] += [3.0, 0.0]
                xyz[2] = np.nan
                sigma[2] = partial_sigma
            tracker.step(uv, xyz, sigma)
        return abs(np.degrees(tracker.joints[59, 3]))

    assert thumb_abduction(0.0) > 4.0   # trusted like a whole marker, the bias is followed
    assert thumb_abduction(4.0) < 2.0


def test_a_hidden_finger_the_camera_sees_past_is_flexed_out_of_sight(rng):
    # the index finger curls behind an occluder while the filter still has it half open: its
    # PIP, DIP and tip markers are unseen, and the depth image shows the background where the
    # filter puts them. Flexed until they would be hidden, it comes close to its true flexion.
    g = HandGeometry.reference()
    cal = calibrated(g, rng)
    open_q = GRASP * 0.3
    curled = open_q.copy()
    curled[[5, 7]] = [1.2, 1.3]  # index MCP and PIP flexion
    pos, rot, _ = motion(n_cal=60, n_reach=1, n_hold=0)
    truth = true_markers(pos[:60], rot[:60], np.tile(curled, (60, 1)), g)

    def depth_image(markers):
        depth = np.full((480, 640), 1.5, np.float32)  # the far wall
        near = markers[[i for i in range(21) if i not in (6, 7, 8)]]
        for p in near:  # the seen markers' surroundings: the hand
            u, v = np.rint(CAM.project(p)).astype(int)
            depth[max(v - 12, 0) : v + 13, max(u - 12, 0) : u + 13] = p[2]
        for p in markers[[6, 7, 8]]:  # an occluder in front of the curled finger
            u, v = np.rint(CAM.project(p)).astype(int)
            depth[max(v - 10, 0) : v + 11, max(u - 10, 0) : u + 11] = p[2] - 0.05
        return depth

    def index_error(use_depth):
        tracker = HandTracker(cal, CAM, 1 / 30, 60, TrackerSettings(curl_view_cos=1.01), initial_joints=open_q)
        seen = np.setdiff1d(np.arange(21), [6, 7, 8])
        for m in truth:
            tracker.step(CAM.project(m[seen]), m[seen], None, depth_image(m) if use_depth else None)
        return rmse_deg(tracker.joints[59, [5, 7]], curled[[5, 7]])

    assert index_error(False) > 25.0  # where it was last seen
    assert index_error(True) < 15.0


def test_compiled_pose_kinematics_match_the_hand_model(rng):
    from synergrasp.estimation.handmodel import JOINT_LIMITS, markers_in_camera
    from synergrasp.estimation.handmodel import pose_markers
    from synergrasp.rotations import matrix_to_rpy

    g = HandGeometry.reference().scaled(1.1)
    states = np.hstack([rng.normal(0, 0.3, (30, 3)), rng.normal(0, 0.8, (30, 3)),
                        rng.uniform(JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1], (30, 17))])
    states[0, 3:6] = 0.0  # the small-angle branch
    ref = Rotation.from_rotvec([0.4, -1.0, 2.0]).as_matrix()
    rot = ref @ Rotation.from_rotvec(states[:, 3:6]).as_matrix()
    expected = markers_in_camera(np.hstack([states[:, :3], matrix_to_rpy(rot), states[:, 6:]]), g)
    np.testing.assert_allclose(pose_markers(states, ref, g), expected, atol=1e-12)


def test_a_hand_held_by_pixels_alone_is_lost_not_tracked(rng):
    """Only 2-D detections (no depth) for a while: pixels hold the hand's depth loosely, so after
    ``starve_frames`` such frames the tracker reports the hand lost instead of drifting on; with
    depth back, a window of frames the filter explains resumes tracking."""
    cal, _, dets = edited_session(rng, range(50, 70), lambda uv, xyz, lab: (uv, np.full_like(xyz, np.nan), lab))
    tracker = run(HandTracker(cal, CAM, 1 / 30, len(dets), TrackerSettings()), dets)
    assert (tracker.status[cal.frame_end : 50] == TRACKING).all()
    assert (tracker.status[53:70] == LOST).all()
    assert (tracker.status[80:] == TRACKING).all()


def test_a_partly_hidden_marker_whose_depth_is_off_keeps_its_pixels(rng):
    """The index tip seen partly hidden for 20 frames, its depth 4 cm in front of it (an occluder's
    edge): its 3-D pair fails the posterior's outlier test, and its pixels are used instead, so the
    tip stays assigned and the finger where it is."""
    g = HandGeometry.reference()
    cal = calibrated(g, rng)
    q = GRASP * 0.3
    pos, rot, _ = motion(n_cal=45, n_reach=1, n_hold=0)
    truth = true_markers(pos[:45], rot[:45], np.tile(q, (45, 1)), g)
    tracker = HandTracker(cal, CAM, 1 / 30, 45, TrackerSettings(), initial_joints=q)
    tip = 8
    for k, m in enumerate(truth):
        uv, xyz, sigma = CAM.project(m), m.copy(), np.zeros(21)
        if k >= 25:
            xyz[tip] *= 1.0 - 0.04 / np.linalg.norm(xyz[tip])
            sigma[tip] = 1.0
        tracker.step(uv, xyz, sigma)
    assert (tracker.assignment[25:, tip] == tip).all()
    assert rmse_deg(tracker.joints[25:, 5:8], q[5:8]) < 1.0


def test_a_hand_seen_only_by_its_wrist_and_thumb_keeps_its_wrist_orientation(rng):
    """Forty frames of the hold in which only the wrist and the thumb's CMC, MCP and IP markers are
    detected (its tip and the fingers behind the object): two palm-fixed markers leave the wrist's
    rotation about them to the thumb's joints; it is held where the palm was last seen (within
    3°), and the hand stays tracked. Without the hold the rotation wanders by tens of degrees."""
    cal, rot, dets = edited_session(rng, range(50, 90), lambda uv, xyz, lab: (uv[lab <= 3], xyz[lab <= 3], lab[lab <= 3]),
                                    n_hold=60)

    def tracked(settings):
        tracker = run(HandTracker(cal, CAM, 1 / 30, len(dets), settings), dets)
        rel = np.einsum("fji,fjk->fik", tracker.rotation[50:90], rot[50:90])
        return tracker, np.degrees(Rotation.from_matrix(rel).magnitude()).max()

    held, error = tracked(TrackerSettings())
    assert (held.status[cal.frame_end:] == TRACKING).all()
    assert error < 3.0
    assert tracked(TrackerSettings(min_palm_markers=0))[1] > 20.0  # the hold, not the markers, keeps it


def test_a_finger_seen_by_a_partly_hidden_pip_marker_alone_keeps_its_abduction(rng):
    """The index finger's DIP and tip hidden from frame 25 and its PIP marker partly hidden, its
    depth 2 cm in front of it (an occluder's edge): the pixels alone leave MCP flexion and
    abduction to trade along the ray, so the abduction is drawn to the synergy prior's value given
    the other joints and the finger stays within 3°; without that pull (σ 10 rad) it drifts by
    more than 10°."""
    g = HandGeometry.reference()
    cal = calibrated(g, rng)
    q = GRASP * 0.5
    pos, rot, _ = motion(n_cal=70, n_reach=1, n_hold=0)
    truth = true_markers(pos[:70], rot[:70], np.tile(q, (70, 1)), g)
    pip, hidden = 6, [7, 8]

    def worst_error_deg(sigma_abd):
        tracker = HandTracker(cal, CAM, 1 / 30, 70, TrackerSettings(coupled_abd_sigma=sigma_abd), initial_joints=q)
        for k, m in enumerate(truth):
            uv, xyz, sigma = CAM.project(m), m.copy(), np.zeros(21)
            keep = np.ones(21, dtype=bool)
            if k >= 25:
                keep[hidden] = False
                xyz[pip] *= 1.0 - 0.02 / np.linalg.norm(xyz[pip])
                sigma[pip] = 3.0
            tracker.step(uv[keep], xyz[keep], sigma[keep])
        return np.degrees(np.abs(tracker.joints[40:, 5:8] - q[5:8])).max()

    assert worst_error_deg(TrackerSettings().coupled_abd_sigma) < 3.0
    assert worst_error_deg(10.0) > 10.0
