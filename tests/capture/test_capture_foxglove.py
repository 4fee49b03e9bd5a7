"""Our zero-copy foxglove.RawImage decoder against protobuf's own, in any field order."""

import numpy as np
import pytest

from synergrasp.capture import foxglove
from synergrasp.errors import SessionError


def test_raw_image_matches_protobuf_and_is_zero_copy(rng):
    data = rng.integers(0, 256, 4 * 3 * 3, dtype=np.uint8).tobytes()
    wire = bytearray(foxglove.encode_raw_image(7_000_000_123, "cam", 4, 3, "rgb8", 12, data))
    ref = foxglove._message_class(foxglove.RAW_IMAGE).FromString(bytes(wire))
    ours = foxglove.decode_raw_image(memoryview(wire))
    assert (ours.stamp_ns, ours.frame_id, ours.width, ours.height, ours.encoding, ours.step) == (
        ref.timestamp.ToNanoseconds(), ref.frame_id, ref.width, ref.height, ref.encoding, ref.step)
    assert bytes(ours.data) == ref.data == data
    assert not ours.data.readonly  # a view into the writable buffer, not a copy
    assert foxglove.stamp_of(wire) == 7_000_000_123


def test_fields_in_any_order_and_unknown_fields():
    from google.protobuf.timestamp_pb2 import Timestamp

    cls = foxglove._message_class(foxglove.RAW_IMAGE)
    body = cls(width=2, height=1, encoding="16UC1", step=4, data=b"\x01\x02\x03\x04").SerializeToString()
    stamp = Timestamp(seconds=-2, nanos=5).SerializeToString()
    unknown = bytes([15 << 3 | 0, 42])  # field 15, varint
    wire = body + unknown + bytes([0x0A, len(stamp)]) + stamp  # the timestamp last
    assert cls.FromString(wire).timestamp.ToNanoseconds() == -2 * 10**9 + 5
    ours = foxglove.decode_raw_image(wire)
    assert (ours.stamp_ns, ours.width, ours.height, ours.encoding, bytes(ours.data)) == (
        -2 * 10**9 + 5, 2, 1, "16UC1", b"\x01\x02\x03\x04")
    assert foxglove.stamp_of(wire) == -2 * 10**9 + 5
    assert foxglove.stamp_of(body) == 0  # no timestamp: zero, as protobuf reads it


def test_cut_messages_are_session_errors():
    wire = foxglove.encode_raw_image(1, "cam", 2, 2, "rgb8", 6, bytes(12))
    with pytest.raises(SessionError):
        foxglove.decode_raw_image(wire[:-3])
    with pytest.raises(SessionError):
        foxglove.decode_camera_calibration(b"\x0a\xff")
