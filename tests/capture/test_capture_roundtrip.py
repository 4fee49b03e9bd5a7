"""Write → read round trips of sessions in both profiles and every encoding; other tools read our files."""

import numpy as np
import pytest

from synergrasp.capture.camera import Intrinsics
from synergrasp.capture.session import open_session
from synergrasp.capture.writer import SessionWriter

W, H, N = 64, 48, 6
K = Intrinsics(W, H, 52.5, 51.0, 31.5, 23.5, distortion=[0.05, -0.1, 0.001, -0.002, 0.01])
META = {"subject": "3", "object": "ball", "grasp_type": "power", "trial": "2"}
STAMPS = [1_700_000_000_000_000_000 + i * 33_333_333 + (i % 3) * 1000 for i in range(N)]


def noisy_frames(rng, n=N):
    colors = [rng.integers(0, 256, (H, W, 3), dtype=np.uint8) for _ in range(n)]
    mm = [rng.integers(300, 3000, (H, W)) for _ in range(n)]
    # Depths within 0.4 mm of a whole mm, so the 16UC1 rounding is unambiguous.
    depths = [((m + rng.uniform(-0.4, 0.4, m.shape)) / 1000.0).astype(np.float32) for m in mm]
    for d in depths:
        d[rng.random(d.shape) < 0.1] = np.nan
    return colors, depths, mm


def smooth_frames(rng, n=3):
    v, u = np.mgrid[0:H, 0:W]
    colors = []
    for i in range(n):
        img = np.stack([100 + 80 * np.sin((u + 3 * i) / 9.0), 120 + 60 * np.cos(v / 7.0), 90 + 40 * np.sin((u + v) / 11.0)], -1)
        colors.append(np.clip(img + rng.normal(0, 1.0, img.shape), 0, 255).astype(np.uint8))
    depths = [np.full((H, W), 0.8 + 0.01 * i, np.float32) for i in range(n)]
    return colors, depths


def write(path, colors, depths, **kw):
    with SessionWriter(path, K, metadata=META, **kw) as writer:
        for stamp, c, d in zip(STAMPS, colors, depths):
            writer.write(stamp, c, d)


@pytest.mark.parametrize("profile", ["ros2", "foxglove"])
@pytest.mark.parametrize("color_encoding", ["rgb8", "bgr8", "png"])
def test_round_trip_bit_exact(tmp_path, rng, profile, color_encoding):
    colors, depths, mm = noisy_frames(rng)
    path = tmp_path / "s.mcap"
    write(path, colors, depths, profile=profile, color_encoding=color_encoding, compression="lz4")
    with open_session(path) as s:
        assert s.frame_count == N and s.problems == []
        assert s.intrinsics == K
        assert s.metadata == META
        assert s.rate_hz == pytest.approx(30.0, rel=1e-3)
        frames = list(s.frames())
    assert [f.index for f in frames] == list(range(N))
    assert [f.stamp_ns for f in frames] == STAMPS
    assert [f.t for f in frames] == [(st - STAMPS[0]) / 1e9 for st in STAMPS]
    for f, c, d, m in zip(frames, colors, depths, mm):
        assert f.color.dtype == np.uint8 and f.color.shape == (H, W, 3) and f.color.flags.writeable
        assert np.array_equal(f.color, c)
        expected = np.where(np.isnan(d), np.nan, (m / 1000.0)).astype(np.float32)
        assert f.depth.dtype == np.float32
        assert np.array_equal(f.depth, expected, equal_nan=True)


@pytest.mark.parametrize("profile", ["ros2", "foxglove"])
@pytest.mark.parametrize("compression", ["none", "lz4", "zstd"])
def test_32fc1_depth_is_exact(tmp_path, rng, profile, compression):
    colors, depths, _ = noisy_frames(rng, 3)
    depths[0][0, :3] = [0.0, np.inf, -np.inf]  # invalid in a 32FC1 image
    path = tmp_path / "s.mcap"
    write(path, colors, depths, profile=profile, depth_encoding="32FC1", compression=compression)
    with open_session(path) as s:
        frames = list(s.frames())
    assert len(frames) == 3
    assert np.isnan(frames[0].depth[0, :3]).all()
    depths[0][0, :3] = np.nan
    for f, d in zip(frames, depths):
        assert np.array_equal(f.depth, d, equal_nan=True)


@pytest.mark.parametrize("profile", ["ros2", "foxglove"])
def test_jpeg_color_is_close(tmp_path, rng, profile):
    colors, depths = smooth_frames(rng)
    path = tmp_path / "s.mcap"
    write(path, colors, depths, profile=profile, color_encoding="jpeg")
    with open_session(path) as s:
        assert s.channels[[c["role"] for c in s.channels].index("color")]["topic"].endswith("/compressed")
        frames = list(s.frames())
    assert len(frames) == 3
    for f, c in zip(frames, colors):
        err = np.abs(f.color.astype(int) - c.astype(int))
        assert err.mean() < 4.0 and np.percentile(err, 99) < 25


def test_16uc1_invalid_and_out_of_range_depth(tmp_path, rng):
    colors, depths, _ = noisy_frames(rng, 1)
    depths[0][0, :4] = [0.0, 0.0004, 70.0, -1.0]  # 0 mm, rounds to 0, beyond 65.535 m, negative
    depths[0][1, 0] = 65.535
    path = tmp_path / "s.mcap"
    write(path, colors, depths)
    with open_session(path) as s:
        (frame,) = s.frames()
    assert np.isnan(frame.depth[0, :4]).all()
    assert frame.depth[1, 0] == np.float32(65.535)


def test_frames_slice_and_no_metadata(tmp_path, rng):
    colors, depths, _ = noisy_frames(rng)
    path = tmp_path / "s.mcap"
    with SessionWriter(path, K) as writer:
        for stamp, c, d in zip(STAMPS, colors, depths):
            writer.write(stamp, c, d)
    with open_session(path) as s:
        assert s.metadata == {}
        assert [f.index for f in s.frames(2, 5)] == [2, 3, 4]
        assert [f.index for f in s.frames(4)] == [4, 5]
        assert np.array_equal(next(s.frames(3)).color, colors[3])
        assert s.duration_s == pytest.approx(N / s.rate_hz)


def test_writer_is_atomic_and_rejects_bad_frames(tmp_path, rng):
    from synergrasp.errors import SessionError

    colors, depths, _ = noisy_frames(rng, 2)
    path = tmp_path / "s.mcap"
    with pytest.raises(SessionError, match="64x48"):
        with SessionWriter(path, K) as writer:
            writer.write(0, colors[0], depths[0])
            writer.write(1, colors[1][:40], depths[1][:40])
    assert not path.exists() and list(tmp_path.iterdir()) == []
    with pytest.raises(SessionError, match="uint8"):
        with SessionWriter(path, K) as writer:
            writer.write(0, colors[0].astype(float), depths[0])
    with pytest.raises(SessionError, match="unknown colour encoding"):
        SessionWriter(path, K, color_encoding="yuv422")
    assert list(tmp_path.iterdir()) == []


def test_mcap_ros2_decoder_reads_our_messages(tmp_path, rng):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    colors, depths, mm = noisy_frames(rng, 2)
    path = tmp_path / "s.mcap"
    write(path, colors, depths)
    jpeg = tmp_path / "j.mcap"
    write(jpeg, *smooth_frames(rng, 2), color_encoding="jpeg")
    seen = {}
    with open(path, "rb") as fh:
        for schema, channel, message, ros in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            seen.setdefault(schema.name, []).append((channel.topic, ros))
    infos = seen["sensor_msgs/msg/CameraInfo"]
    assert len(infos) == 2
    info = infos[0][1]
    assert (info.width, info.height, info.distortion_model) == (W, H, "plumb_bob")
    assert np.allclose(info.k, K.matrix().ravel()) and np.allclose(info.d, K.distortion)
    assert np.allclose(info.p, np.hstack([K.matrix(), np.zeros((3, 1))]).ravel())
    images = {topic: ros for topic, ros in seen["sensor_msgs/msg/Image"][:2]}
    color = images["/camera/color/image_raw"]
    assert color.header.stamp.sec * 10**9 + color.header.stamp.nanosec == STAMPS[0]
    assert color.header.frame_id == "camera_color_optical_frame"
    assert (color.encoding, color.width, color.height, color.step) == ("rgb8", W, H, 3 * W)
    assert np.array_equal(np.frombuffer(bytes(color.data), np.uint8).reshape(H, W, 3), colors[0])
    depth = images["/camera/aligned_depth_to_color/image_raw"]
    assert (depth.encoding, depth.step) == ("16UC1", 2 * W)
    raw = np.frombuffer(bytes(depth.data), "<u2").reshape(H, W)
    assert np.array_equal(raw, np.where(np.isnan(depths[0]), 0, mm[0]))
    with open(jpeg, "rb") as fh:
        decoded = [(s.name, r) for s, _, _, r in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages()]
    compressed = [r for name, r in decoded if name == "sensor_msgs/msg/CompressedImage"]
    assert len(compressed) == 2 and compressed[0].format == "jpeg" and bytes(compressed[0].data[:2]) == b"\xff\xd8"


def test_mcap_protobuf_decoder_reads_our_messages(tmp_path, rng):
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    colors, depths, _ = noisy_frames(rng, 2)
    path = tmp_path / "s.mcap"
    write(path, colors, depths, profile="foxglove")
    seen = {}
    with open(path, "rb") as fh:
        for schema, channel, message, msg in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            seen.setdefault(schema.name, []).append(msg)
    calibration = seen["foxglove.CameraCalibration"][0]
    assert np.allclose(calibration.K, K.matrix().ravel()) and calibration.width == W
    raw = seen["foxglove.RawImage"][0]
    assert raw.encoding == "rgb8" and raw.timestamp.ToNanoseconds() == STAMPS[0]
    assert np.array_equal(np.frombuffer(raw.data, np.uint8).reshape(H, W, 3), colors[0])


def test_frames_are_independent_of_later_reads(tmp_path, rng):
    colors, depths, _ = noisy_frames(rng, 3)
    path = tmp_path / "s.mcap"
    write(path, colors, depths)
    with open_session(path) as s:
        first = list(s.frames())
        for f in first:
            f.color[:] = 0
            f.depth[:] = 0
        again = list(s.frames())
    for f, c in zip(again, colors):
        assert np.array_equal(f.color, c)
        assert not np.any(f.depth == 0)


def test_16uc1_every_millimetre_value_is_the_nearest_float32_metre():
    from synergrasp.capture.encodings import depth_from_raw

    mm = np.arange(65536, dtype=np.uint16).reshape(256, 256)
    expected = (mm.astype(np.float64) / 1000.0).astype(np.float32)
    expected[mm == 0] = np.nan
    little = depth_from_raw(mm.astype("<u2").tobytes(), 256, 256, "16UC1", 512)
    big = depth_from_raw(mm.astype(">u2").tobytes(), 256, 256, "16UC1", 512, is_bigendian=True)
    np.testing.assert_array_equal(little, expected)
    np.testing.assert_array_equal(big, expected)
    assert little.dtype == np.float32


@pytest.mark.parametrize("profile", ["ros2", "foxglove"])
def test_the_same_session_is_the_same_bytes_whatever_the_hash_seed(tmp_path, profile):
    """The writer numbers its schemas in the topics' order, not in a set's (which Python's string
    hashing reorders from one process to the next)."""
    import os
    import subprocess
    import sys

    script = ("import sys, numpy as np\n"
              "from synergrasp.capture.camera import Intrinsics\n"
              "from synergrasp.capture.writer import SessionWriter\n"
              f"with SessionWriter(sys.argv[1], Intrinsics(8, 6, 5.0, 5.0, 3.5, 2.5), profile={profile!r}) as w:\n"
              "    w.write(1_000_000_000, np.zeros((6, 8, 3), np.uint8), np.ones((6, 8), np.float32))\n")
    out = []
    for seed in ("1", "2", "3"):
        path = tmp_path / f"s{seed}.mcap"
        subprocess.run([sys.executable, "-c", script, str(path)], check=True, env={**os.environ, "PYTHONHASHSEED": seed})
        out.append(path.read_bytes())
    assert out[0] == out[1] == out[2]
