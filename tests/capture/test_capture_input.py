"""Reading other people's sessions: channel discovery, topic flags, pairing, truncation, bad input, the CLI."""

import json
import logging
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from synergrasp.capture import ros2msg
from synergrasp.capture.camera import Intrinsics
from synergrasp.capture.pairing import pair_nearest
from synergrasp.capture.session import open_session
from synergrasp.capture.writer import SessionWriter
from synergrasp.cli import main
from synergrasp.errors import SessionError

W, H = 64, 48
K = Intrinsics(W, H, 50.0, 50.0, 31.5, 23.5)
PERIOD = 33_333_333


def images(rng, n):
    colors = [rng.integers(0, 256, (H, W, 3), dtype=np.uint8) for _ in range(n)]
    depths = [rng.uniform(0.4, 1.6, (H, W)).astype(np.float32) for _ in range(n)]
    return colors, depths


def write_session(path, rng, n=5, **kw):
    colors, depths = images(rng, n)
    with SessionWriter(path, K, **kw) as writer:
        for i in range(n):
            writer.write(i * PERIOD, colors[i], depths[i])
    return colors, depths


def write_raw(path, messages):
    """An MCAP of ROS 2 messages: ``messages`` is a list of (topic, schema name, stamp ns, CDR bytes)."""
    from mcap.writer import Writer

    with open(path, "wb") as fh:
        writer = Writer(fh)
        writer.start(profile="ros2", library="test")
        schemas, chans = {}, {}
        for topic, schema, stamp, data in messages:
            if schema not in schemas:
                text = ros2msg.SCHEMAS.get(schema, "string data\n").encode()
                schemas[schema] = writer.register_schema(schema, "ros2msg", text)
            if topic not in chans:
                chans[topic] = writer.register_channel(topic, "cdr", schemas[schema])
            writer.add_message(chans[topic], log_time=stamp, data=data, publish_time=stamp)
        writer.finish()


def image_msg(stamp, encoding="rgb8", width=W, height=H, fill=0):
    bpp = {"rgb8": 3, "bgr8": 3, "16UC1": 2, "32FC1": 4, "yuv422": 2, "mono8": 1}[encoding]
    data = bytes([fill]) * (width * height * bpp)
    return ros2msg.encode_image(stamp, "cam", width, height, encoding, width * bpp, data)


def info_msg(stamp, k=K):
    return ros2msg.encode_camera_info(stamp, "cam", k)


def frame_messages(n, color_topic="/c", depth_topic="/d", info_topic="/i", depth_offset=0, **kw):
    out = []
    for i in range(n):
        out.append((info_topic, ros2msg.CAMERA_INFO, i * PERIOD, info_msg(i * PERIOD)))
        out.append((color_topic, ros2msg.IMAGE, i * PERIOD, image_msg(i * PERIOD, fill=i, **kw)))
        out.append((depth_topic, ros2msg.IMAGE, i * PERIOD + depth_offset, image_msg(i * PERIOD + depth_offset, "16UC1", fill=i + 1)))
    return out


def roles(session):
    return {c["role"]: c["topic"] for c in session.channels if c["role"]}


def test_realsense_454_topic_names_are_found(tmp_path, rng):
    path = tmp_path / "rs.mcap"
    topics = {"color": "/camera/camera/color/image_raw", "depth": "/camera/camera/aligned_depth_to_color/image_raw",
              "info": "/camera/camera/color/camera_info"}
    colors, _ = write_session(path, rng, topics=topics)
    with open_session(path) as s:
        assert roles(s) == {"color": topics["color"], "depth": topics["depth"], "info": topics["info"]}
        assert s.frame_count == 5 and np.array_equal(next(s.frames()).color, colors[0])


def test_any_topic_whose_schema_and_encoding_fit(tmp_path):
    path = tmp_path / "odd.mcap"
    # An unregistered depth stream too: the registered one wins, wherever it is in the list.
    messages = frame_messages(3, "/cam/rgb", "/cam/aligned_depth_to_color/raw", "/cam/rgb_info")
    messages += [("/cam/depth/raw", ros2msg.IMAGE, i * PERIOD, image_msg(i * PERIOD, "16UC1")) for i in range(3)]
    messages += [("/chatter", "std_msgs/msg/String", 0, b"\x00\x01\x00\x00\x03\x00\x00\x00hi\x00")]
    write_raw(path, messages)
    with open_session(path) as s:
        assert roles(s) == {"color": "/cam/rgb", "depth": "/cam/aligned_depth_to_color/raw", "info": "/cam/rgb_info"}
        assert s.intrinsics == K
        frames = list(s.frames())
    assert [f.color[0, 0, 0] for f in frames] == [0, 1, 2]
    assert [f.depth[0, 0] for f in frames] == pytest.approx([(257 * (i + 1)) / 1000 for i in range(3)])


def test_topic_flags_override_discovery(tmp_path, rng):
    path = tmp_path / "two.mcap"
    messages = frame_messages(3, "/camera/color/image_raw", "/camera/aligned_depth_to_color/image_raw",
                              "/camera/color/camera_info")
    messages += [("/other/image", ros2msg.IMAGE, i * PERIOD, image_msg(i * PERIOD, "bgr8", fill=200)) for i in range(3)]
    write_raw(path, messages)
    with open_session(path) as s:
        assert next(s.frames()).color[0, 0, 0] == 0
    with open_session(path, color_topic="/other/image") as s:
        assert roles(s)["color"] == "/other/image" and next(s.frames()).color[0, 0, 0] == 200
    with pytest.raises(SessionError, match="no channel '/nope'.*channels: /camera"):
        open_session(path, color_topic="/nope")
    with pytest.raises(SessionError, match="holds '16UC1' images, not colour"):
        open_session(path, color_topic="/camera/aligned_depth_to_color/image_raw")
    with pytest.raises(SessionError, match="is not a camera-info channel"):
        open_session(path, info_topic="/other/image")
    assert main(["session", "info", str(path), "--json", "--color-topic", "/other/image",
                 "--depth-topic", "/camera/aligned_depth_to_color/image_raw",
                 "--info-topic", "/camera/color/camera_info"]) == 0


def test_pairing_tolerates_jitter_and_counts_the_unpaired(tmp_path):
    path = tmp_path / "jitter.mcap"
    messages = frame_messages(6, depth_offset=9_000_000)  # 9 ms late: within half a period
    messages += [("/d", ros2msg.IMAGE, 10 * PERIOD, image_msg(10 * PERIOD, "16UC1"))]  # a lonely depth image
    messages += [("/c", ros2msg.IMAGE, 20 * PERIOD, image_msg(20 * PERIOD))]  # a lonely colour image
    write_raw(path, messages)
    with open_session(path) as s:
        assert s.frame_count == 6
        assert s.problems == ["1 colour and 1 depth images have no partner within half a frame period (16.7 ms)"]
        assert [f.stamp_ns for f in s.frames()] == [i * PERIOD for i in range(6)]
    late = tmp_path / "late.mcap"
    write_raw(late, frame_messages(4, depth_offset=20_000_000))  # 20 ms late: pairs with the next colour
    with open_session(late) as s:
        assert s.frame_count == 3 and "1 colour and 1 depth" in s.problems[0]
        assert [f.color[0, 0, 0] for f in s.frames()] == [1, 2, 3]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 10**9), max_size=30), st.lists(st.integers(0, 10**9), max_size=30),
       st.integers(1, 10**8))
def test_pair_nearest_is_one_to_one_and_within_tolerance(color, depth, tol):
    c, d = np.array(sorted(color), np.int64), np.array(sorted(depth), np.int64)
    ci, di = pair_nearest(c, d, tol)
    assert len(set(ci.tolist())) == len(ci) and len(set(di.tolist())) == len(di)
    assert np.all(np.abs(c[ci] - d[di]) <= tol)
    assert np.all(np.diff(ci) > 0)
    for i in set(range(len(c))) - set(ci.tolist()):  # a colour left alone had no free depth near it
        near = np.abs(d - c[i]) <= tol
        assert not near.any() or np.isin(np.flatnonzero(near), di).any()


@pytest.mark.parametrize("compression", ["none", "lz4"])
def test_truncated_mid_chunk_gives_the_frames_before_the_cut(tmp_path, rng, compression, caplog):
    path = tmp_path / "full.mcap"
    colors, depths = write_session(path, rng, n=12, compression=compression)  # one chunk: the cut is inside it
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    with caplog.at_level(logging.WARNING, logger="synergrasp"):
        s = open_session(cut)
    assert re.search(r"cut\.mcap: truncated: .* frames before the cut", caplog.text)
    with s:
        assert 0 < s.frame_count < 12
        assert any(f"{s.frame_count} frames before the cut" in p for p in s.problems)
        for f in s.frames():
            assert np.array_equal(f.color, colors[f.index])
    assert main(["session", "info", str(cut), "--json"]) == 0


def test_truncated_before_any_frame_is_an_error(tmp_path, rng, capsys):
    path = tmp_path / "full.mcap"
    write_session(path, rng, n=3)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:2000])
    with pytest.raises(SessionError, match="truncated .* no complete frame"):
        open_session(cut)
    assert main(["session", "info", str(cut)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "truncated" in err[0]


def test_no_image_channels_lists_the_channels(tmp_path):
    path = tmp_path / "none.mcap"
    write_raw(path, [("/chatter", "std_msgs/msg/String", 0, b"\x00\x01\x00\x00\x03\x00\x00\x00hi\x00"),
                     ("/camera/color/camera_info", ros2msg.CAMERA_INFO, 0, info_msg(0))])
    with pytest.raises(SessionError, match=r"no colour and depth image channel; channels: .*"
                                           r"/camera/color/camera_info \(sensor_msgs/msg/CameraInfo, 1 msgs\), "
                                           r"/chatter \(std_msgs/msg/String, 1 msgs\)"):
        open_session(path)


def test_unknown_encoding(tmp_path):
    path = tmp_path / "grey.mcap"
    write_raw(path, frame_messages(2, encoding="mono8"))
    with pytest.raises(SessionError, match="unknown colour encoding 'mono8'"):
        open_session(path)


def _color_bytes(rgb: np.ndarray, encoding: str) -> bytes:
    """rgb (H, W, 3) uint8 as the raw bytes of ``encoding`` (the alpha channel 255)."""
    alpha = np.full(rgb.shape[:2] + (1,), 255, np.uint8)
    return {"rgba8": np.concatenate([rgb, alpha], -1), "bgra8": np.concatenate([rgb[..., ::-1], alpha], -1),
            "8UC3": rgb[..., ::-1], "8UC4": np.concatenate([rgb[..., ::-1], alpha], -1)}[encoding].tobytes()


@pytest.mark.parametrize("encoding", ["rgba8", "bgra8", "8UC3", "8UC4"])
def test_four_channel_and_opencv_color_encodings_read_as_rgb(tmp_path, rng, encoding):
    path = tmp_path / f"{encoding}.mcap"
    colors = [rng.integers(0, 256, (H, W, 3), dtype=np.uint8) for _ in range(2)]
    messages = []
    for i, rgb in enumerate(colors):
        data = _color_bytes(rgb, encoding)
        messages += [("/i", ros2msg.CAMERA_INFO, i * PERIOD, info_msg(i * PERIOD)),
                     ("/c", ros2msg.IMAGE, i * PERIOD, ros2msg.encode_image(i * PERIOD, "cam", W, H, encoding, len(data) // H, data)),
                     ("/d", ros2msg.IMAGE, i * PERIOD, image_msg(i * PERIOD, "16UC1", fill=1))]
    write_raw(path, messages)
    with open_session(path) as s:
        assert [np.array_equal(f.color, c) for f, c in zip(s.frames(), colors)] == [True, True]


@pytest.mark.parametrize("encoding, order", [("yuv422", "UYVY"), ("yuv422_yuy2", "YUYV")])
def test_packed_yuv422_color_reads_as_rgb(tmp_path, encoding, order):
    # BT.601 limited range: pure blue is Y 41, U 240, V 110 (a marker's colour, near enough)
    y, u, v = 41, 240, 110
    pair = {"UYVY": [u, y, v, y], "YUYV": [y, u, y, v]}[order]
    data = bytes(pair) * (W * H // 2)
    path = tmp_path / "yuv.mcap"
    write_raw(path, [("/i", ros2msg.CAMERA_INFO, 0, info_msg(0)),
                     ("/c", ros2msg.IMAGE, 0, ros2msg.encode_image(0, "cam", W, H, encoding, 2 * W, data)),
                     ("/d", ros2msg.IMAGE, 0, image_msg(0, "16UC1", fill=1))])
    with open_session(path) as s:
        rgb = next(s.frames()).color.astype(int)
    assert rgb.shape == (H, W, 3) and np.ptp(rgb.reshape(-1, 3), axis=0).max() == 0
    assert rgb[0, 0, 2] > 240 and rgb[0, 0, 0] < 15 and rgb[0, 0, 1] < 15


def test_an_infrared_stream_does_not_shadow_the_color_one(tmp_path):
    path = tmp_path / "ir.mcap"
    messages = [("/cam/infra1/image_rect_raw", ros2msg.IMAGE, i * PERIOD, image_msg(i * PERIOD, "mono8")) for i in range(2)]
    messages += frame_messages(2, "/cam/rgb", "/cam/depth", "/cam/rgb_info")
    write_raw(path, messages)
    with open_session(path) as s:
        assert roles(s)["color"] == "/cam/rgb" and len(list(s.frames())) == 2


def test_color_and_depth_of_different_sizes(tmp_path):
    path = tmp_path / "sizes.mcap"
    messages = [m for m in frame_messages(2) if m[0] != "/d"]
    messages += [("/d", ros2msg.IMAGE, i * PERIOD, image_msg(i * PERIOD, "16UC1", 32, 24)) for i in range(2)]
    write_raw(path, messages)
    with pytest.raises(SessionError, match="colour is 64x48 but depth is 32x24"):
        open_session(path)


def test_missing_camera_info_unless_intrinsics_given(tmp_path, capsys):
    path = tmp_path / "noinfo.mcap"
    write_raw(path, [m for m in frame_messages(3) if m[0] != "/i"])
    with pytest.raises(SessionError, match="no camera info channel; pass intrinsics"):
        open_session(path)
    with open_session(path, intrinsics=Intrinsics.from_string("50,50,31.5,23.5")) as s:
        assert s.intrinsics == K and s.frame_count == 3
    assert main(["session", "info", str(path)]) == 1
    assert "--intrinsics" in capsys.readouterr().err
    assert main(["session", "info", str(path), "--json", "--intrinsics", "50,50,31.5,23.5"]) == 0
    assert json.loads(capsys.readouterr().out)["intrinsics"]["fx"] == 50.0
    with pytest.raises(SessionError, match="intrinsics are for 640x480, the images are 64x48"):
        open_session(path, intrinsics=Intrinsics(640, 480, 50, 50, 320, 240))


def test_camera_info_of_another_size(tmp_path):
    path = tmp_path / "info.mcap"
    big = Intrinsics(1280, 720, 900, 900, 640, 360)
    write_raw(path, [m if m[0] != "/i" else (m[0], m[1], m[2], info_msg(m[2], big)) for m in frame_messages(2)])
    with pytest.raises(SessionError, match="camera info on /i is for 1280x720, the images are 64x48"):
        open_session(path)


def test_not_an_mcap_file(tmp_path):
    for content in (b"", b"hello world, not mcap at all"):
        path = tmp_path / "x.mcap"
        path.write_bytes(content)
        with pytest.raises(SessionError, match="not an MCAP file"):
            open_session(path)
    with pytest.raises(SessionError, match="no such session file"):
        open_session(tmp_path / "missing.mcap")


def test_session_info_json(tmp_path, rng, capsys):
    path = tmp_path / "s.mcap"
    write_session(path, rng, n=4, metadata={"subject": "1", "object": "ball", "grasp_type": "power", "trial": "1"})
    assert main(["session", "info", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["frames"] == 4
    assert out["rate_hz"] == pytest.approx(30.0)
    assert out["duration_s"] == pytest.approx(4 / 30.0)
    assert (out["width"], out["height"]) == (W, H)
    assert out["metadata"] == {"subject": "1", "object": "ball", "grasp_type": "power", "trial": "1"}
    assert out["problems"] == []
    by_role = {c["role"]: c for c in out["channels"]}
    assert by_role["color"]["encoding"] == "rgb8" and by_role["depth"]["encoding"] == "16UC1"
    assert by_role["info"]["schema"] == "sensor_msgs/msg/CameraInfo"
    assert main(["session", "info", str(path)]) == 0
    assert "frames" in capsys.readouterr().out


def test_no_warning_for_a_complete_file(tmp_path, rng, caplog):
    path = tmp_path / "s.mcap"
    write_session(path, rng, n=2)
    with caplog.at_level(logging.DEBUG, logger="synergrasp"), open_session(path) as s:
        assert s.problems == []
    assert not caplog.records


def test_ros_compressed_color_with_image_transport_format(tmp_path, rng):
    import cv2

    color = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    png = cv2.imencode(".png", color[..., ::-1])[1]
    path = tmp_path / "it.mcap"
    messages = [m for m in frame_messages(2) if m[0] != "/c"]
    messages += [("/camera/color/image_raw/compressed", ros2msg.COMPRESSED_IMAGE, i * PERIOD,
                  ros2msg.encode_compressed_image(i * PERIOD, "cam", "rgb8; png compressed bgr8", png)) for i in range(2)]
    write_raw(path, messages)
    with open_session(path) as s:
        assert roles(s)["color"] == "/camera/color/image_raw/compressed"
        assert all(np.array_equal(f.color, color) for f in s.frames())


def test_compressed_depth_is_a_clear_error(tmp_path):
    path = tmp_path / "cd.mcap"
    messages = [m for m in frame_messages(2) if m[0] != "/d"]
    messages += [("/d", ros2msg.COMPRESSED_IMAGE, i * PERIOD,
                  ros2msg.encode_compressed_image(i * PERIOD, "cam", "16UC1; compressedDepth png", b"\x00" * 16))
                 for i in range(2)]
    write_raw(path, messages)
    with pytest.raises(SessionError, match="depth channel /d is compressed"):
        open_session(path)


def test_images_without_header_stamps_pair_by_log_time(tmp_path):
    path = tmp_path / "nostamp.mcap"
    messages = []
    for i in range(3):
        t = i * PERIOD
        messages.append(("/i", ros2msg.CAMERA_INFO, t, info_msg(0)))
        messages.append(("/c", ros2msg.IMAGE, t, image_msg(0, fill=i)))
        messages.append(("/d", ros2msg.IMAGE, t + 1_000_000, image_msg(0, "16UC1")))
    write_raw(path, messages)
    with open_session(path) as s:
        assert s.frame_count == 3 and "log time" in s.problems[0]
        assert [(f.stamp_ns, f.color[0, 0, 0]) for f in s.frames()] == [(i * PERIOD, i) for i in range(3)]


def test_depth_in_another_frame_than_color_is_reported(tmp_path, caplog):
    path = tmp_path / "unregistered.mcap"
    messages = []
    for i in range(2):
        depth = ros2msg.encode_image(i * PERIOD, "camera_depth_optical_frame", W, H, "16UC1", 2 * W, bytes(2 * W * H))
        messages += [("/i", ros2msg.CAMERA_INFO, i * PERIOD, info_msg(i * PERIOD)),
                     ("/c", ros2msg.IMAGE, i * PERIOD, image_msg(i * PERIOD)),      # frame "cam"
                     ("/d", ros2msg.IMAGE, i * PERIOD, depth)]
    write_raw(path, messages)
    with caplog.at_level(logging.WARNING, logger="synergrasp"), open_session(path) as s:
        assert any("camera_depth_optical_frame" in p for p in s.problems) and s.frame_count == 2
    assert "cannot be registered to the colour image (no camera info" in caplog.text
