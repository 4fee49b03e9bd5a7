"""The synergy prior: the conditional Gaussian, the shipped prior's provenance, and a finger hidden
for a second following it and coming back."""

from __future__ import annotations

import numpy as np
import pytest

from synergrasp.estimation.handmodel import JOINT_NAMES, HandGeometry
from synergrasp.datasets.synergy_prior import SOURCE, build_prior
from synergrasp.estimation.synergy_prior import SynergyPrior, generic_prior
from synergrasp.estimation.tracker import HandTracker, TrackerSettings
from test_estimation import CAM, GRASP, calibrated, detections, motion, true_markers


def test_conditional_gaussian_of_two_correlated_joints_has_the_textbook_answer():
    cov = np.eye(17) * 0.01
    cov[5, 5], cov[8, 8] = 0.04, 0.09
    cov[5, 8] = cov[8, 5] = 0.048  # correlation 0.8
    prior = SynergyPrior(np.full(17, 0.5), cov)
    seen = np.full(16, 0.5)
    seen[5] = 0.7  # joint 5 is 0.2 above its mean (joint 8 is hidden, so joint 5 is seen[5])
    mean, c = prior.conditional(np.array([8]), seen)
    assert mean[0] == pytest.approx(0.5 + 0.048 / 0.04 * 0.2)
    assert c[0, 0] == pytest.approx(0.09 - 0.048**2 / 0.04)


def test_probabilistic_pca_keeps_the_postures_mean_and_their_variance_in_the_subspace(rng):
    basis = np.linalg.qr(rng.normal(size=(17, 2)))[0]
    x = rng.normal(size=(400, 2)) * [0.5, 0.2] @ basis.T + 0.3 + rng.normal(size=(400, 17)) * 0.01
    prior = SynergyPrior.from_postures(x, components=2)
    np.testing.assert_allclose(prior.mean, x.mean(axis=0), atol=1e-12)
    np.testing.assert_allclose(basis.T @ prior.cov @ basis, basis.T @ np.cov(x.T) @ basis, atol=1e-3)
    assert np.linalg.eigvalsh(prior.cov).min() > 0  # full rank: every joint is predicted


@pytest.mark.slow
def test_the_shipped_prior_is_the_projects_own_generated_grasps():
    shipped = generic_prior()
    rebuilt = build_prior()
    np.testing.assert_allclose(shipped.mean, rebuilt.mean, atol=1e-9)
    np.testing.assert_allclose(shipped.cov, rebuilt.cov, atol=1e-9)
    assert shipped.source == rebuilt.source == SOURCE


def test_a_finger_hidden_for_a_second_follows_the_prior_and_returns(rng):
    g = HandGeometry.reference()
    cal = calibrated(g, rng)
    prior = generic_prior()
    ring = [JOINT_NAMES.index(n) for n in ("ring_mcp_flex", "ring_mcp_abd", "ring_pip_flex")]
    others = np.setdiff1d(np.arange(17), ring)
    # the hand closes while the ring finger's PIP, DIP and tip markers are hidden for 30 frames,
    # then hold still and seen again
    pos, rot, q = motion(n_cal=1, n_reach=45, n_hold=30, grasp=GRASP)
    truth = true_markers(pos, rot, q, g)
    hide = np.zeros(len(q), bool)
    hide[10:40] = True
    dets = detections(truth, rng, permute=False)

    def run(settings):
        tracker = HandTracker(cal, CAM, 1 / 30, len(dets), settings, initial_joints=q[0])
        for i, (uv, xyz, labels) in enumerate(dets):
            keep = ~(hide[i] & np.isin(labels, [14, 15, 16]))
            tracker.step(uv[keep], xyz[keep])
        return tracker

    on, off = run(TrackerSettings(synergy_prior=True)), run(TrackerSettings(synergy_prior=False))
    expected = np.array([prior.conditional(np.array(ring), on.joints[i, others])[0] for i in range(30, 40)])
    # while hidden it follows the prior's prediction from the seen joints, not the last seen posture
    gap_on = np.abs(on.joints[30:40][:, ring] - expected).mean()
    gap_off = np.abs(off.joints[30:40][:, ring] - expected).mean()
    assert gap_on < 0.5 * gap_off
    # seen again: back on the truth within 10 frames
    assert np.degrees(np.abs(on.joints[50:, ring] - q[50:, ring]).max()) < 3.0


def test_track_takes_the_prior_from_a_grasp_database(tmp_path, capsys):
    """``track --prior-db DB``: the prior of the database's grasps (here the West–Hogan glove
    sample's); a database with too few grasps (a 3-grasp glove file) is one line and exit 1."""
    import json
    from pathlib import Path

    from synergrasp.cli import main
    from synergrasp.datasets.generator import GeneratorSettings, SessionSpec, generate_session

    db, few = tmp_path / "g.sqlite", tmp_path / "few.sqlite"
    data = Path(__file__).parents[1] / "data"
    assert main(["db", "import-glove", str(data / "X_R2G_SUBJECTbyOBJECT_raw.mat"), "--format", "west-hogan",
                 "--db", str(db)]) == 0
    assert main(["db", "import-glove", str(data / "glove.csv"), "--format", "csv", "--db", str(few)]) == 0
    settings = GeneratorSettings(calibration_s=1.0, reach_s=0.3, close_s=0.2, hold_s=0.3)
    gen = generate_session(SessionSpec(1, "ball", "power", 1, seed=3), tmp_path, settings)
    capsys.readouterr()
    assert main(["track", str(gen.mcap), "-o", str(tmp_path / "t.parquet"), "--prior-db", str(db), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["synergy_prior"].startswith(f"database {db}") and (tmp_path / "t.parquet").is_file()
    assert main(["track", str(gen.mcap), "-o", str(tmp_path / "u.parquet"), "--prior-db", str(few)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and "synergy prior needs" in err[0]


def test_a_finger_hidden_in_a_still_hold_stays_where_it_was_last_seen(rng):
    """The ring finger held straight beside flexed fingers (not a posture the prior expects), its
    PIP, DIP and tip hidden while the hand holds still: nothing moves that a synergy would couple
    it to, so the prior does not drag it towards the population's grasp (as it does when it pulls
    on every frame)."""
    g = HandGeometry.reference()
    cal = calibrated(g, rng)
    ring = [JOINT_NAMES.index(n) for n in ("ring_mcp_flex", "ring_mcp_abd", "ring_pip_flex")]
    posture = GRASP.copy()
    posture[ring] = [0.0, 0.0, 0.1]
    pos, rot, _ = motion(n_cal=60, n_reach=1, n_hold=0)
    q = np.tile(posture, (60, 1))
    dets = detections(true_markers(pos[:60], rot[:60], q, g), rng, permute=False)
    others = np.setdiff1d(np.arange(17), ring)
    pulled = generic_prior().conditional(np.array(ring), posture[others])[0]
    assert np.degrees(np.abs(pulled - posture[ring]).max()) > 20  # where the prior would put it

    def ring_error(settings):
        tracker = HandTracker(cal, CAM, 1 / 30, len(dets), settings, initial_joints=q[0])
        for i, (uv, xyz, labels) in enumerate(dets):
            keep = ~((i >= 20) & np.isin(labels, [14, 15, 16]))
            tracker.step(uv[keep], xyz[keep])
        return np.degrees(np.abs(tracker.joints[20:, ring] - q[20:, ring]).max())

    # seen from the side (no curl prior: that one would curl a finger hidden under the palm)
    # as without the prior: the hidden finger keeps (and drifts from) its last estimate
    kept = ring_error(TrackerSettings(curl_view_cos=1.01))
    assert kept < 10.0 and kept == pytest.approx(ring_error(TrackerSettings(curl_view_cos=1.01, synergy_prior=False)))
    assert ring_error(TrackerSettings(curl_view_cos=1.01, synergy_min_rate=0.0)) > kept + 20.0
