"""Our CDR codec against mcap-ros2-support's, both ways, over the string lengths that move the alignment."""

import numpy as np
import pytest

from synergrasp.capture import ros2msg
from synergrasp.capture.camera import Intrinsics

K = Intrinsics(5, 3, 4.0, 4.5, 2.0, 1.0, distortion=[0.1, -0.05, 0.001, 0.002, 0.003, 0.01, 0.02, 0.03],
               model="rational_polynomial")


def _their_encoder(name):
    from mcap_ros2._dynamic import serialize_dynamic

    return serialize_dynamic(name, ros2msg.SCHEMAS[name])[name]


def _their_decoder(name):
    from mcap_ros2._dynamic import generate_dynamic

    return generate_dynamic(name, ros2msg.SCHEMAS[name])[name]


@pytest.mark.parametrize("frame_id", ["", "a", "ab", "abc", "abcd", "camera_color_optical_frame"])
@pytest.mark.parametrize("encoding", ["rgb8", "16UC1", "32FC1"])
def test_image_matches_mcap_ros2(frame_id, encoding, rng):
    bpp = {"rgb8": 3, "16UC1": 2, "32FC1": 4}[encoding]
    data = rng.integers(0, 256, 5 * 3 * bpp, dtype=np.uint8).tobytes()
    stamp = 1_234_567_890_123_456_789
    ours = ros2msg.encode_image(stamp, frame_id, 5, 3, encoding, 5 * bpp, data)
    msg = _their_decoder(ros2msg.IMAGE)(ours)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id) == (1_234_567_890, 123_456_789, frame_id)
    assert (msg.height, msg.width, msg.encoding, msg.step, bytes(msg.data)) == (3, 5, encoding, 5 * bpp, data)
    theirs = _their_encoder(ros2msg.IMAGE)({
        "header": {"stamp": {"sec": 1_234_567_890, "nanosec": 123_456_789}, "frame_id": frame_id},
        "height": 3, "width": 5, "encoding": encoding, "is_bigendian": 0, "step": 5 * bpp, "data": data,
    })
    assert bytes(theirs) == ours
    back = ros2msg.decode_image(memoryview(theirs))
    assert (back.stamp_ns, back.frame_id, back.width, back.height, back.encoding, back.step) == (
        stamp, frame_id, 5, 3, encoding, 5 * bpp)
    assert bytes(back.data) == data


@pytest.mark.parametrize("frame_id", ["", "ab", "abc", "abcdefg"])
@pytest.mark.parametrize("distortion", [[], [0.1, -0.2, 0.0, 0.001, 0.0], K.distortion.tolist()])
def test_camera_info_matches_mcap_ros2(frame_id, distortion):
    k = Intrinsics(640, 480, 615.5, 614.25, 321.0, 238.5, distortion=distortion)
    ours = ros2msg.encode_camera_info(42, frame_id, k)
    msg = _their_decoder(ros2msg.CAMERA_INFO)(ours)
    assert (msg.width, msg.height, msg.header.frame_id) == (640, 480, frame_id)
    assert list(msg.d) == list(distortion)
    assert list(msg.k) == k.matrix().ravel().tolist()
    assert list(msg.r) == np.eye(3).ravel().tolist()
    back = ros2msg.decode_camera_info(memoryview(ours))
    assert back == k


@pytest.mark.parametrize("fmt", ["jpeg", "png", "rgb8; jpeg compressed bgr8"])
def test_compressed_image_matches_mcap_ros2(fmt):
    data = bytes(range(7))
    ours = ros2msg.encode_compressed_image(5_000_000_001, "cam", fmt, data)
    msg = _their_decoder(ros2msg.COMPRESSED_IMAGE)(ours)
    assert (msg.format, bytes(msg.data), msg.header.stamp.sec, msg.header.stamp.nanosec) == (fmt, data, 5, 1)
    back = ros2msg.decode_compressed_image(memoryview(ours))
    assert (back.stamp_ns, back.format, bytes(back.data)) == (5_000_000_001, fmt, data)
    assert ros2msg.stamp_of(ours) == 5_000_000_001
