"""Depth registered to the colour camera: for sessions whose depth image is the depth camera's own.

An RGB-D camera's depth and colour images come from two cameras a few centimetres apart; drivers
can publish the depth re-projected into the colour camera (realsense-ros ``align_depth``), and the
pipeline needs it so (a marker's colour pixel reads its depth). When a session holds the depth
camera's own image instead, its camera info gives the depth intrinsics and ``/tf_static`` (or
``/tf``) the rigid transform between the two optical frames; :func:`register_depth` re-projects it:
each depth pixel is back-projected, moved into the colour frame and splatted over the colour pixels
its footprint covers (its four corners projected, as librealsense aligns), the nearest surface
winning where several land. Lens distortion is not applied (rectified depth; the colour camera's is
small on the cameras this targets).
"""

from __future__ import annotations

from collections import deque
from functools import lru_cache

import numpy as np

from synergrasp.capture._kernels import splat_nb
from synergrasp.capture.camera import Intrinsics
from synergrasp.errors import SessionError

TF_SCHEMAS = ("tf2_msgs/msg/TFMessage", "tf2_msgs/TFMessage")


def _transform_matrix(translation, quaternion_xyzw) -> np.ndarray:
    """(4, 4) rigid transform from a translation (3,) m and a unit quaternion (x, y, z, w)."""
    from scipy.spatial.transform import Rotation

    q = np.asarray(quaternion_xyzw, dtype=float)
    if not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-9:
        raise SessionError(f"a transform has an invalid rotation quaternion {q.tolist()}")
    out = np.eye(4)
    out[:3, :3] = Rotation.from_quat(q).as_matrix()
    out[:3, 3] = np.asarray(translation, dtype=float)
    return out


@lru_cache(maxsize=4)
def _tf_decoder(schema_name: str, schema_text: bytes):
    from mcap_ros2._dynamic import generate_dynamic

    return generate_dynamic(schema_name, schema_text.decode())[schema_name]


def decode_tf(data, schema_name: str, schema_text: bytes) -> list[tuple[str, str, np.ndarray]]:
    """(parent frame, child frame, T_parent_child (4, 4)) of each transform in a ROS 2 TFMessage
    (CDR bytes ``data``; the schema as the file records it)."""
    try:
        msg = _tf_decoder(schema_name, bytes(schema_text))(bytes(data))
    except Exception as exc:  # the generic decoder raises many kinds on a foreign or corrupt message
        raise SessionError(f"a malformed {schema_name} message ({exc})") from None
    out = []
    for t in msg.transforms:
        tr, rot = t.transform.translation, t.transform.rotation
        out.append((t.header.frame_id.lstrip("/"), t.child_frame_id.lstrip("/"),
                    _transform_matrix([tr.x, tr.y, tr.z], [rot.x, rot.y, rot.z, rot.w])))
    return out


def chain_transform(transforms: list[tuple[str, str, np.ndarray]], target: str, source: str) -> np.ndarray | None:
    """T (4, 4) taking points in frame ``source`` to frame ``target`` through the tree of transforms
    (each edge walked either way), or None when the two frames are not connected."""
    target, source = target.lstrip("/"), source.lstrip("/")
    edges: dict[str, list[tuple[str, np.ndarray]]] = {}
    for parent, child, t in transforms:
        edges.setdefault(child, []).append((parent, t))                 # child point → parent frame
        edges.setdefault(parent, []).append((child, np.linalg.inv(t)))
    best = {source: np.eye(4)}
    queue = deque([source])
    while queue:
        frame = queue.popleft()
        if frame == target:
            return best[frame]
        for other, t in edges.get(frame, []):
            if other not in best:
                best[other] = t @ best[frame]
                queue.append(other)
    return None


def register_depth(depth: np.ndarray, k_depth: Intrinsics, color_from_depth: np.ndarray, k_color: Intrinsics) -> np.ndarray:
    """The depth image (Hd, Wd) float32 m (NaN invalid) of the depth camera re-projected into the
    colour camera: (Hc, Wc) float32 m along the colour camera's axis, NaN where nothing lands.

    color_from_depth (4, 4): takes points in the depth camera's optical frame to the colour camera's.
    """
    if depth.shape != (k_depth.height, k_depth.width):
        raise SessionError(f"depth is {depth.shape[1]}x{depth.shape[0]} but its camera info is for "
                           f"{k_depth.width}x{k_depth.height}")
    out = np.full((k_color.height, k_color.width), np.inf, np.float32)
    splat_nb(np.ascontiguousarray(depth, dtype=np.float32), k_depth.fx, k_depth.fy, k_depth.cx, k_depth.cy,
             np.ascontiguousarray(color_from_depth[:3, :3]), np.ascontiguousarray(color_from_depth[:3, 3]),
             k_color.fx, k_color.fy, k_color.cx, k_color.cy, out)
    out[np.isinf(out)] = np.nan
    return out
