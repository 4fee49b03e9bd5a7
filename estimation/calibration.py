"""Per-subject calibration from the opening calibration posture (hand flat, palm down, fingers forward).

From unlabelled 3-D detections of the first frames, with no ground truth:

1. the calibration window: it ends when the hand starts to move (:class:`MotionWatch`);
2. the stable points of the window (:func:`_consensus_points`): detections clustered across frames;
3. which point is which marker (:func:`_label_markers`): a reference hand template, oriented by the
   geometry (palm plane normal away from the camera since the palm faces the table, fingers along
   the long axis, the wrist the end far from the fingertips, the thumb on +Z of a right hand), is
   fitted by a similarity ICP whose correspondences come from Hungarian assignment, so distractors
   stay unlabelled;
4. the subject's geometry (:func:`_fit_geometry`): the hand is flat and every marker rides on a joint
   centre, so segment lengths are marker distances (averaged over the window's frames) and splay
   angles are directions in the palm plane; the wrist pose is the hand frame those markers define;
5. the task frame (:func:`_task_frame`): origin under the calibration wrist on the table, X forward
   along the hand, Z up; the table is a RANSAC plane of the depth image (:func:`_fit_table_plane`),
   or the palm plane lowered by the hand's thickness when no depth supports it.

What the calibration could not see it assumes, and says so: each assumption is a
:class:`~synergrasp.estimation.subject.Fallback` naming the joints it makes uncertain and by how
much (a marker taken from the template is off by about ``template_sigma_m``, hands differing per
finger by some 10 %). With a subject's geometry from an earlier session (``geometry=``) only the
wrist's start pose and the task frame come from this one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from synergrasp.checks import check_fields
from synergrasp.errors import TrackingError
from synergrasp.estimation.assignment import assign
from synergrasp.estimation.handmodel import (
    FINGER_MARKERS, FINGERS, LONG_FINGERS, N_MARKERS, PALM_MARKERS, HandGeometry, markers_in_hand,
)
from synergrasp.estimation.subject import Fallback


@dataclass(frozen=True)
class CalibrationSettings:
    """Calibration parameters (m, frames)."""

    min_frames: int = 8              # fewest frames a calibration may use
    max_frames: int = 120            # the calibration posture is held ≈1–2 s at 30 fps
    motion_threshold_m: float = 0.004  # median marker displacement that counts as motion
    motion_frames: int = 3           # consecutive moving frames that end the calibration
    cluster_radius_m: float = 0.008  # detections of one marker across frames
    min_presence: float = 0.4        # fraction of frames a stable point must appear in
    hand_neighbourhood_m: float = 0.12  # hand markers have many neighbours within this radius
    hand_thickness_m: float = 0.02   # marker plane above the table when depth gives no table
    table_tolerance_m: float = 0.005  # RANSAC inlier distance for the table plane
    table_max_tilt_deg: float = 25.0  # table normal vs palm normal
    ransac_iterations: int = 200
    seed: int = 0
    template_sigma_m: float = 0.005  # a marker taken from the template is off by about this
    table_fallback_m: float = 0.01   # height error of a table taken from the palm plane

    def __post_init__(self):
        check_fields(self, TrackingError, positive=("motion_threshold_m", "cluster_radius_m", "hand_neighbourhood_m", "hand_thickness_m", "table_tolerance_m",
                        "table_max_tilt_deg", "template_sigma_m"),
              non_negative=("table_fallback_m",), fractions=("min_presence",),
              at_least={"min_frames": 1, "max_frames": self.min_frames, "motion_frames": 1, "ransac_iterations": 1})


@dataclass
class Calibration:
    """A subject's calibration.

    geometry: the hand model fitted to this subject. rotation (3, 3), origin (3,): the hand frame
    in the camera frame during calibration (Kabsch fit of the model's palm markers). markers: (21, 3) mean marker positions (camera, m).
    frame_end: first frame after the calibration window. task_frame: (4, 4) T_task_camera.
    table: (4,) plane n·p + d = 0 in the camera frame, n pointing up. fallbacks: what was assumed
    and its consequence; problems: the same as one line each.
    """

    geometry: HandGeometry
    rotation: np.ndarray
    origin: np.ndarray
    markers: np.ndarray
    frame_end: int
    task_frame: np.ndarray
    table: np.ndarray
    fallbacks: list[Fallback] = field(default_factory=list)

    @property
    def problems(self) -> list[str]:
        return [f.describe() for f in self.fallbacks]


class MotionWatch:
    """Detects when the hand leaves the calibration posture, frame by frame.

    The reference is the first frame's 3-D detections; a frame's motion is the median distance
    from each reference point to its nearest detection (the median ignores static distractors
    and a few lost markers). Calibration ends ``motion_frames`` consecutive moving frames later,
    at the first of them.
    """

    def __init__(self, settings: CalibrationSettings | None = None):
        self.settings = settings or CalibrationSettings()
        self.reference: np.ndarray | None = None
        self.count = 0
        self._run = 0
        self.end: int | None = None

    def push(self, xyz: np.ndarray) -> bool:
        """Add one frame's (N, 3) detections (NaN rows ignored). Returns True once motion started."""
        s = self.settings
        pts = xyz[np.isfinite(xyz).all(axis=1)]
        index = self.count
        self.count += 1
        if self.end is not None:
            return True
        if self.reference is None or len(self.reference) < 6:
            self.reference = pts
            return False
        if len(pts) == 0:
            moving = True
        else:
            d = np.linalg.norm(self.reference[:, None, :] - pts[None, :, :], axis=2).min(axis=1)
            moving = float(np.median(d)) > s.motion_threshold_m
        self._run = self._run + 1 if moving else 0
        if (self._run >= s.motion_frames and index + 1 - self._run >= s.min_frames) or self.count >= s.max_frames:
            self.end = index + 1 - self._run if self._run >= s.motion_frames else self.count
            return True
        return False


def _consensus_points(clouds: list[np.ndarray], settings: CalibrationSettings | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Points that stay put over the calibration frames.

    clouds: per frame (N_i, 3) detections (camera, m). Returns (points (P, 3) cluster means,
    per_frame (F, P, 3) each cluster's detection in each frame, NaN when absent).
    """
    s = settings or CalibrationSettings()
    sums: list[np.ndarray] = []
    counts: list[int] = []
    members: list[list[tuple[int, np.ndarray]]] = []
    for f, cloud in enumerate(clouds):
        pts = cloud[np.isfinite(cloud).all(axis=1)]
        centres = np.array([sm / c for sm, c in zip(sums, counts)]) if sums else np.zeros((0, 3))
        if len(centres) and len(pts):
            d2 = ((pts[:, None, :] - centres[None, :, :]) ** 2).sum(axis=2)
            rows, cols = assign(d2, s.cluster_radius_m**2)
        else:
            rows = cols = np.zeros(0, dtype=int)
        taken = np.zeros(len(pts), dtype=bool)
        for r, c in zip(rows, cols):
            sums[c] = sums[c] + pts[r]
            counts[c] += 1
            members[c].append((f, pts[r]))
            taken[r] = True
        for p in pts[~taken]:
            sums.append(p.copy())
            counts.append(1)
            members.append([(f, p)])
    keep = [k for k, c in enumerate(counts) if c >= s.min_presence * len(clouds)]
    per_frame = np.full((len(clouds), len(keep), 3), np.nan)
    for j, k in enumerate(keep):
        for f, p in members[k]:
            per_frame[f, j] = p
    points = np.array([sums[k] / counts[k] for k in keep]).reshape(-1, 3)
    return points, per_frame


def _umeyama(src: np.ndarray, dst: np.ndarray, with_scale: bool = True) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares similarity dst ≈ s·R·src + t (Kabsch/Umeyama). src, dst: (K, 3). Returns (s, R, t)."""
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - mu_s, dst - mu_d
    u, sig, vt = np.linalg.svd(b.T @ a / len(src), full_matrices=False)
    d = np.sign(np.linalg.det(u @ vt))
    e = np.array([1.0, 1.0, d])
    rot = (u * e) @ vt
    scale = float((sig * e).sum() / (a**2).sum() * len(src)) if with_scale else 1.0
    return scale, rot, mu_d - scale * rot @ mu_s


def _kabsch(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rigid dst ≈ R·src + t. src, dst: (K, 3), K ≥ 3. Returns (R (3, 3), t (3,))."""
    _, rot, t = _umeyama(src, dst, with_scale=False)
    return rot, t


def _template_fit(points: np.ndarray, template: np.ndarray, scale: float, rot: np.ndarray, t: np.ndarray,
                  iterations: int = 20) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """Similarity ICP of the template onto points with Hungarian correspondences."""
    rows = cols = np.zeros(0, dtype=int)
    previous = None
    for it in range(iterations):
        pred = scale * template @ rot.T + t
        gate = (scale * (0.035 if it < 5 else 0.015)) ** 2
        d2 = ((points[:, None, :] - pred[None, :, :]) ** 2).sum(axis=2)
        rows, cols = assign(d2, gate)
        if len(rows) < 6:
            return scale, rot, t, rows, cols, np.inf
        pairs = (it >= 5, rows.tobytes(), cols.tobytes())
        if pairs == previous:  # the correspondences no longer change: converged
            break
        previous = pairs
        scale, rot, t = _umeyama(template[cols], points[rows])
    pred = scale * template @ rot.T + t
    res = ((points[rows] - pred[cols]) ** 2).sum(axis=1)
    miss = N_MARKERS - len(rows)
    cost = float(res.sum() + miss * (0.015 * scale) ** 2)
    return scale, rot, t, rows, cols, cost


def _label_markers(points: np.ndarray, settings: CalibrationSettings | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Which stable point is which marker, from geometry alone.

    points: (P, 3) camera frame, the hand flat and palm down (its normal away from the camera).
    Returns (labels (21,) point index or −1 when a marker was not seen, fitted template (21, 3)).
    Raises TrackingError when no hand-shaped set of points is found.
    """
    s = settings or CalibrationSettings()
    if len(points) < 10:
        raise TrackingError(f"calibration found only {len(points)} stable markers (a hand has {N_MARKERS})")
    d = np.linalg.norm(points[:, None] - points[None], axis=2)
    dense = (d < s.hand_neighbourhood_m).sum(axis=1) >= 8
    core = points[dense] if dense.sum() >= 10 else points
    centre = core.mean(axis=0)
    _, _, vt = np.linalg.svd(core - centre, full_matrices=False)
    normal = vt[2] if vt[2] @ centre > 0 else -vt[2]  # the palm faces the table, away from the camera
    template = markers_in_hand(np.zeros(17), HandGeometry.reference())
    t_centre = template.mean(axis=0)
    scale0 = np.sqrt(((core - centre) ** 2).sum(axis=1).mean() / ((template - t_centre) ** 2).sum(axis=1).mean())
    best = None
    for sign in (1.0, -1.0):
        axis = sign * vt[0]
        for ang in np.radians([-40, -20, 0, 20, 40]):
            # rotate the long axis about the palm normal (the thumb skews the principal axis)
            x = np.cos(ang) * axis + np.sin(ang) * np.cross(normal, axis)
            rot = np.column_stack([x, normal, np.cross(x, normal)])
            t = centre - scale0 * rot @ t_centre
            fit = _template_fit(points, template, scale0, rot, t)
            if best is None or fit[-1] < best[-1]:
                best = fit
    scale, rot, t, rows, cols, cost = best
    if not np.isfinite(cost) or len(rows) < 15:
        raise TrackingError("calibration could not find a flat right hand among the detections")
    labels = np.full(N_MARKERS, -1)
    labels[cols] = rows
    return labels, scale * template @ rot.T + t


def _hand_frame(markers: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The hand frame defined by flat-hand markers (21, 3): X wrist → middle MCP in the palm plane,
    Y the palm normal (sign: the thumb on +Z), origin the wrist marker. Returns (R (3, 3), origin (3,))."""
    origin = markers[0]
    centre = markers.mean(axis=0)
    _, _, vt = np.linalg.svd(markers - centre, full_matrices=False)
    n = vt[2]
    x = markers[9] - origin
    x = x - (x @ n) * n
    x /= np.linalg.norm(x)
    z = np.cross(x, n)
    if ((markers[FINGER_MARKERS["thumb"][1:]] - origin) @ z).mean() < 0:
        n = -n
        z = -z
    return np.column_stack([x, n, z]), origin


def _fit_geometry(per_frame: np.ndarray) -> tuple[HandGeometry, np.ndarray, np.ndarray, np.ndarray]:
    """The subject's hand from labelled calibration frames.

    per_frame: (F, 21, 3) camera frame, NaN where a marker was not seen. Segment lengths are the
    per-frame marker distances averaged over frames; positions and directions come from the mean
    markers expressed in the hand frame and flattened onto the palm plane.
    Returns (geometry, R (3, 3), origin (3,), mean markers (21, 3)).
    """
    mean = np.nanmean(per_frame, axis=0)
    if not np.isfinite(mean).all():
        raise TrackingError("calibration did not see every marker")
    rot, origin = _hand_frame(mean)
    local = (mean - origin) @ rot
    local[:, 1] = 0.0

    def seg(a: int, b: int) -> float:
        dist = np.linalg.norm(per_frame[:, a] - per_frame[:, b], axis=1)
        return float(np.nanmean(dist))

    def splay(base: int, tip: int) -> float:
        d = local[tip] - local[base]
        return float(np.arctan2(d[2], d[0]))

    idx = [FINGER_MARKERS[f] for f in LONG_FINGERS]
    thumb = FINGER_MARKERS["thumb"]
    geometry = HandGeometry(
        mcp=np.array([local[i[0]] for i in idx]),
        splay=np.array([splay(i[0], i[3]) for i in idx]),
        lengths=np.array([[seg(i[k], i[k + 1]) for k in range(3)] for i in idx]),
        thumb_cmc=local[thumb[0]].copy(),
        thumb_splay=splay(thumb[0], thumb[3]),
        thumb_lengths=np.array([seg(thumb[k], thumb[k + 1]) for k in range(3)]),
    )
    if not 0.10 < geometry.hand_length < 0.32:
        raise TrackingError(f"calibrated hand length {geometry.hand_length:.3f} m is not a human hand's")
    return geometry, rot, origin, mean


def _fit_table_plane(points: np.ndarray, palm_rotation: np.ndarray, palm_origin: np.ndarray,
                     settings: CalibrationSettings | None = None) -> np.ndarray | None:
    """RANSAC plane of depth points (N, 3) under the flat hand, or None when none is convincing.

    The plane must be nearly parallel to the palm and lie on the palm's side (the hand's +Y) within
    0–8 cm of the wrist marker. Returns (4,) [n, d] with n·p + d = 0 and n pointing up (−Y).
    """
    s = settings or CalibrationSettings()
    pts = points[np.isfinite(points).all(axis=1)]
    if len(pts) < 50:
        return None
    rng = np.random.default_rng(s.seed)
    down = palm_rotation[:, 1]
    # all hypotheses at once: (K, 3) planes through random triplets
    tri = pts[rng.integers(0, len(pts), size=(s.ransac_iterations, 3))]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-9
    n = n[ok] / norm[ok, None]
    n *= -np.sign(n @ down)[:, None]  # pointing up, against the palm normal
    d = -(n * tri[ok, 0]).sum(axis=1)
    height = n @ palm_origin + d  # the wrist marker above each plane
    keep = (-(n @ down) >= np.cos(np.radians(s.table_max_tilt_deg))) & (height > 0.0) & (height < 0.08)
    if not keep.any():
        return None
    n, d = n[keep], d[keep]
    # hypotheses are scored on a random subset (the inlier fraction is what matters, and 2000
    # points measure it to ±1 %); the winner is refined on all of them
    sample = pts if len(pts) <= 2000 else pts[rng.choice(len(pts), 2000, replace=False)]
    counts = (np.abs(sample @ n.T + d) < s.table_tolerance_m).sum(axis=0)
    k = int(np.argmax(counts))
    if counts[k] < 0.2 * len(sample):
        return None
    n, d = n[k], d[k]
    inl = pts[np.abs(pts @ n + d) < s.table_tolerance_m]
    c = inl.mean(axis=0)
    _, _, vt = np.linalg.svd(inl - c, full_matrices=False)
    n = vt[2] if vt[2] @ n > 0 else -vt[2]
    return np.concatenate([n, [-n @ c]])


def _task_frame(rotation: np.ndarray, origin: np.ndarray, table: np.ndarray) -> np.ndarray:
    """T_task_camera (4, 4): origin under the calibration wrist on the table, Z up (the table normal),
    X the hand's X projected on the table, Y = Z × X."""
    up, d = table[:3], table[3]
    o = origin - (up @ origin + d) * up
    x = rotation[:, 0] - (rotation[:, 0] @ up) * up
    x /= np.linalg.norm(x)
    rot = np.column_stack([x, np.cross(up, x), up])  # task axes in the camera frame
    out = np.eye(4)
    out[:3, :3] = rot.T
    out[:3, 3] = -rot.T @ o
    return out


#: Joints that turn each segment of each finger (base to tip), for the consequences of a fallback.
_SEGMENT_JOINTS: dict[str, list[list[str]]] = {
    "thumb": [["thumb_cmc_flex", "thumb_cmc_abd"], ["thumb_mcp_flex", "thumb_mcp_abd"], ["thumb_ip_flex"]],
    **{f: [[f"{f}_mcp_flex", f"{f}_mcp_abd"], [f"{f}_pip_flex"], [f"{f}_pip_flex"]] for f in LONG_FINGERS},
}
_MARKER_PARTS: dict[str, list[str]] = {"thumb": ["CMC", "MCP", "IP", "tip"], **{f: ["MCP", "PIP", "DIP", "tip"] for f in LONG_FINGERS}}


def _unseen_marker_fallback(marker: int, geometry: HandGeometry, sigma_m: float) -> Fallback:
    """The consequence of taking ``marker`` from the template: the joints turning the segments it
    ends or starts are uncertain by about atan(σ / the shorter of those segments)."""
    if marker == 0:
        return Fallback("marker 0 (wrist) unseen at calibration: taken from the template; the wrist "
                        f"position is uncertain by about {1000 * sigma_m:.0f} mm")
    finger = next(f for f in FINGERS if marker in FINGER_MARKERS[f])
    k = FINGER_MARKERS[finger].index(marker)
    lengths = geometry.thumb_lengths if finger == "thumb" else geometry.lengths[LONG_FINGERS.index(finger)]
    segments = [s for s in (k - 1, k) if 0 <= s < 3]
    joints = tuple(dict.fromkeys(j for s in segments for j in _SEGMENT_JOINTS[finger][s]))
    shortest = min(float(lengths[s]) for s in segments)
    return Fallback(f"marker {marker} ({finger} {_MARKER_PARTS[finger][k]}) unseen at calibration: taken from the template",
                    joints, float(np.degrees(np.arctan2(sigma_m, shortest))))


def calibrate(clouds: list[np.ndarray], depth_points: np.ndarray | None = None,
              settings: CalibrationSettings | None = None, frame_end: int | None = None,
              geometry: HandGeometry | None = None) -> Calibration:
    """Calibrate a subject from the calibration window's detections.

    clouds: per frame (N_i, 3) 3-D detections (camera, m) of the window. depth_points: optional
    (M, 3) back-projected depth pixels of one window frame (for the table plane). geometry: the
    subject's hand from an earlier calibration (then only the wrist pose and the task frame are
    fitted here).
    """
    s = settings or CalibrationSettings()
    if len(clouds) < 1:
        raise TrackingError("no frames to calibrate from")
    points, per_cluster = _consensus_points(clouds, s)
    labels, fitted = _label_markers(points, s)
    fallbacks: list[Fallback] = []
    per_frame = np.full((len(clouds), N_MARKERS, 3), np.nan)
    seen = labels >= 0
    per_frame[:, seen] = per_cluster[:, labels[seen]]
    missing = np.flatnonzero(~seen)
    per_frame[:, missing] = fitted[missing]
    if geometry is None:
        geometry, rot, origin, mean = _fit_geometry(per_frame)
        fallbacks += [_unseen_marker_fallback(int(m), geometry, s.template_sigma_m) for m in missing]
    else:
        mean = np.nanmean(per_frame, axis=0)
        if missing.size and np.isin(missing, PALM_MARKERS).any():
            palm = missing[np.isin(missing, PALM_MARKERS)].tolist()
            fallbacks.append(Fallback(f"palm markers {palm} unseen at calibration: the start pose uses the template's"))
    # the wrist pose the tracker starts from: the model's palm markers fitted (Kabsch) to the palm
    # markers averaged over the window (the hand is still while calibrating)
    rot, origin = _kabsch(markers_in_hand(np.zeros(17), geometry)[PALM_MARKERS], mean[PALM_MARKERS])
    table = _fit_table_plane(depth_points, rot, origin, s) if depth_points is not None else None
    if table is None:
        up = -rot[:, 1]
        low = mean[PALM_MARKERS].mean(axis=0) - s.hand_thickness_m * up
        table = np.concatenate([up, [-up @ low]])
        fallbacks.append(Fallback(
            "table plane not found in depth: palm plane lowered by the hand thickness; the task frame's "
            f"height is uncertain by about {1000 * s.table_fallback_m:.0f} mm and its tilt by the palm's "
            "(wrist and grasp poses in the task frame)"))
    return Calibration(
        geometry=geometry, rotation=rot, origin=origin, markers=mean,
        frame_end=len(clouds) if frame_end is None else frame_end,
        task_frame=_task_frame(rot, origin, table), table=table, fallbacks=fallbacks,
    )
