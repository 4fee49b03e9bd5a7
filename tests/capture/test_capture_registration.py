"""Depth registered to colour (capture/registration.py): transforms along a frame tree, the re-projection."""

import logging

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from synergrasp.capture.camera import Intrinsics
from synergrasp.capture.registration import chain_transform, register_depth, _transform_matrix
from synergrasp.errors import SessionError

K_COLOR = Intrinsics(64, 48, 50.0, 50.0, 31.5, 23.5)
K_DEPTH = Intrinsics(80, 60, 60.0, 61.0, 39.0, 30.5)


def _pose(rotvec_deg, t):
    return _transform_matrix(t, Rotation.from_rotvec(np.radians(rotvec_deg)).as_quat())


def test_chain_transform_walks_the_tree_both_ways():
    link_depth = _pose([0, 0, 5], [0.0, 0.0, 0.0])
    depth_optical = _pose([-90, 0, -90], [0.0, 0.0, 0.0])
    link_color = _pose([0, 2, 0], [0.0, 0.015, 0.0])
    color_optical = _pose([-90, 0, -90], [0.0, 0.0, 0.0])
    tree = [("link", "depth", link_depth), ("depth", "depth_optical", depth_optical),
            ("link", "color", link_color), ("color", "color_optical", color_optical)]
    expected = np.linalg.inv(link_color @ color_optical) @ link_depth @ depth_optical
    np.testing.assert_allclose(chain_transform(tree, "color_optical", "depth_optical"), expected, atol=1e-12)
    np.testing.assert_allclose(chain_transform(tree, "/depth_optical", "color_optical"), np.linalg.inv(expected), atol=1e-12)
    np.testing.assert_allclose(chain_transform(tree, "link", "link"), np.eye(4))
    assert chain_transform(tree, "color_optical", "imu") is None


def test_a_tilted_plane_registers_onto_the_color_camera_within_a_millimetre():
    color_from_depth = _pose([0.5, 3.0, -1.0], [0.015, 0.001, -0.002])
    R, t = color_from_depth[:3, :3], color_from_depth[:3, 3]
    n, d = np.array([0.1, -0.05, -1.0]) / np.linalg.norm([0.1, -0.05, -1.0]), -0.8   # n·p = d in the colour frame

    def rays(k):
        u, v = np.meshgrid(np.arange(k.width), np.arange(k.height))
        return np.stack([(u - k.cx) / k.fx, (v - k.cy) / k.fy, np.ones(u.shape)], -1)

    depth = ((d - n @ t) / (rays(K_DEPTH) @ (R.T @ n))).astype(np.float32)   # the depth camera's own image
    truth = d / (rays(K_COLOR) @ n)
    out = register_depth(depth, K_DEPTH, color_from_depth, K_COLOR)
    assert out.shape == (48, 64) and out.dtype == np.float32
    inner = out[4:-4, 4:-4]
    assert np.isfinite(inner).mean() > 0.99
    err = np.abs(out - truth)[np.isfinite(out)]
    assert np.median(err) < 5e-4 and err.max() < 2e-3


def test_the_nearest_surface_wins_where_two_land_on_one_pixel():
    k = Intrinsics(64, 48, 50.0, 50.0, 31.5, 23.5)
    depth = np.full((48, 64), 1.0, np.float32)
    depth[20:28, 28:36] = 0.5                              # a near square in front of a far wall
    depth[0, 0] = np.nan
    out = register_depth(depth, k, _transform_matrix([0.02, 0.0, 0.0], [0, 0, 0, 1]), k)
    # 2 cm to the side moves the square 2 px (f 50 at 0.5 m), the wall 1 px: the square covers the wall
    assert out[24, 33] == pytest.approx(0.5) and out[24, 39] == pytest.approx(1.0)
    assert np.isnan(out[:, :1]).all()                      # nothing lands on the first column
    with pytest.raises(SessionError, match="camera info is for"):
        register_depth(depth[:, :10], k, np.eye(4), k)


TF_SCHEMA = """geometry_msgs/TransformStamped[] transforms
================================================================================
MSG: geometry_msgs/TransformStamped
std_msgs/Header header
string child_frame_id
Transform transform
================================================================================
MSG: geometry_msgs/Transform
Vector3 translation
Quaternion rotation
================================================================================
MSG: geometry_msgs/Vector3
float64 x
float64 y
float64 z
================================================================================
MSG: geometry_msgs/Quaternion
float64 x
float64 y
float64 z
float64 w
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""


def _tf_message(transforms) -> bytes:
    from mcap_ros2._dynamic import serialize_dynamic

    encode = serialize_dynamic("tf2_msgs/msg/TFMessage", TF_SCHEMA)["tf2_msgs/msg/TFMessage"]
    items = []
    for parent, child, t in transforms:
        q = Rotation.from_matrix(t[:3, :3]).as_quat()
        items.append({"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": parent}, "child_frame_id": child,
                      "transform": {"translation": dict(zip("xyz", t[:3, 3])), "rotation": dict(zip("xyzw", q))}})
    return encode({"transforms": items})


def _write(path, messages):
    """MCAP of (topic, schema name, schema text, stamp, CDR bytes)."""
    from mcap.writer import Writer

    with open(path, "wb") as fh:
        writer = Writer(fh)
        writer.start(profile="ros2", library="test")
        schemas, chans = {}, {}
        for topic, name, text, stamp, data in messages:
            if name not in schemas:
                schemas[name] = writer.register_schema(name, "ros2msg", text.encode())
            if topic not in chans:
                chans[topic] = writer.register_channel(topic, "cdr", schemas[name])
            writer.add_message(chans[topic], log_time=stamp, data=data, publish_time=stamp)
        writer.finish()


@pytest.mark.parametrize("with_tf", [True, False])
def test_a_session_with_the_depth_cameras_own_image_is_registered_through_tf_static(tmp_path, with_tf, caplog):
    from synergrasp.capture import ros2msg
    from synergrasp.capture.session import open_session

    link_color = _pose([-90, 0, -90], [0.0, 0.015, 0.0])            # optical frames under a camera link
    link_depth = _pose([-90, 1.0, -90], [0.0, 0.0, 0.0])
    color_from_depth = np.linalg.inv(link_color) @ link_depth
    n, d = np.array([0.0, 0.1, -1.0]) / np.linalg.norm([0.0, 0.1, -1.0]), -0.7
    R, t = color_from_depth[:3, :3], color_from_depth[:3, 3]
    u, v = np.meshgrid(np.arange(K_DEPTH.width), np.arange(K_DEPTH.height))
    rays = np.stack([(u - K_DEPTH.cx) / K_DEPTH.fx, (v - K_DEPTH.cy) / K_DEPTH.fy, np.ones(u.shape)], -1)
    depth_mm = np.rint(1000 * (d - n @ t) / (rays @ (R.T @ n))).astype("<u2")
    color = np.zeros((48, 64, 3), np.uint8)
    S = ros2msg.SCHEMAS
    messages = [("/tf_static", "tf2_msgs/msg/TFMessage", TF_SCHEMA, 0,
                 _tf_message([("link", "color_optical", link_color), ("link", "depth_optical", link_depth)]))] if with_tf else []
    for i in range(2):
        stamp = i * 33_333_333
        messages += [
            ("/cam/color/camera_info", ros2msg.CAMERA_INFO, S[ros2msg.CAMERA_INFO], stamp, ros2msg.encode_camera_info(stamp, "color_optical", K_COLOR)),
            ("/cam/depth/camera_info", ros2msg.CAMERA_INFO, S[ros2msg.CAMERA_INFO], stamp, ros2msg.encode_camera_info(stamp, "depth_optical", K_DEPTH)),
            ("/cam/color/image_raw", ros2msg.IMAGE, S[ros2msg.IMAGE], stamp,
             ros2msg.encode_image(stamp, "color_optical", 64, 48, "rgb8", 64 * 3, color.tobytes())),
            ("/cam/depth/image_rect_raw", ros2msg.IMAGE, S[ros2msg.IMAGE], stamp,
             ros2msg.encode_image(stamp, "depth_optical", K_DEPTH.width, K_DEPTH.height, "16UC1", 2 * K_DEPTH.width, depth_mm.tobytes())),
        ]
    path = tmp_path / "unaligned.mcap"
    _write(path, messages)
    if not with_tf:
        with caplog.at_level(logging.WARNING, logger="synergrasp"), pytest.raises(SessionError, match="colour is 64x48 but depth is 80x60"):
            open_session(path)
        assert "no transform" in caplog.text
        return
    with open_session(path) as s:
        assert s.intrinsics == K_COLOR and any("registered to the colour image" in p for p in s.problems)
        frame = next(s.frames())
    u, v = np.meshgrid(np.arange(64), np.arange(48))
    truth = d / (np.stack([(u - K_COLOR.cx) / K_COLOR.fx, (v - K_COLOR.cy) / K_COLOR.fy, np.ones(u.shape)], -1) @ n)
    assert frame.depth.shape == (48, 64) and np.isfinite(frame.depth[3:-3, 3:-3]).all()
    assert np.nanmedian(np.abs(frame.depth - truth)) < 1e-3      # the mm rounding of 16UC1, and no more
