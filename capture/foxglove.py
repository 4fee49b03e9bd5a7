"""Foxglove image and calibration messages (protobuf): schemas, decoding and encoding.

Channels carry ``foxglove.RawImage``, ``foxglove.CompressedImage`` and ``foxglove.CameraCalibration``
(foxglove-schemas-protobuf); their MCAP schema is the message's FileDescriptorSet
(mcap-protobuf-support builds it), so Foxglove Studio and other tools read what we write. Protobuf's
parser copies a message's bytes twice, so the big ``RawImage`` is read by a small wire-format walker
that leaves its pixels in place; the other messages go through protobuf.
"""

from __future__ import annotations

from synergrasp.capture import ros2msg
from synergrasp.capture.camera import Intrinsics
from synergrasp.errors import SessionError

RAW_IMAGE = "foxglove.RawImage"
COMPRESSED_IMAGE = "foxglove.CompressedImage"
CAMERA_CALIBRATION = "foxglove.CameraCalibration"


def _message_class(name: str):
    from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
    from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

    return {RAW_IMAGE: RawImage, COMPRESSED_IMAGE: CompressedImage, CAMERA_CALIBRATION: CameraCalibration}[name]


def schema_data(name: str) -> bytes:
    """The serialised FileDescriptorSet that is the MCAP schema of message ``name``."""
    from mcap_protobuf.schema import build_file_descriptor_set

    return build_file_descriptor_set(_message_class(name)).SerializeToString()


def _varint(buf, pos: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        byte = buf[pos]
        pos += 1
        value |= (byte & 0x7F) << shift
        if not byte & 0x80:
            return value, pos
        shift += 7


def _timestamp_ns(buf) -> int:
    """ns of a ``google.protobuf.Timestamp`` message (1: int64 seconds, 2: int32 nanos)."""
    sec = nanos = 0
    pos, end = 0, len(buf)
    while pos < end:
        tag, pos = _varint(buf, pos)
        value, pos = _varint(buf, pos)
        if tag == 0x08:
            sec = value - (1 << 64) if value >= 1 << 63 else value
        elif tag == 0x10:
            nanos = value
    return sec * 1_000_000_000 + nanos


def stamp_of(buf) -> int:
    """The ``timestamp`` (field 1, ns) of a Foxglove message; cheap when it leads, as serialisers write it."""
    try:
        if len(buf) and buf[0] == 0x0A:
            n, pos = _varint(buf, 1)
            return _timestamp_ns(buf[pos : pos + n])
        stamp = _fields(buf).get(1)
        return _timestamp_ns(stamp) if isinstance(stamp, memoryview) else 0
    except IndexError:
        raise SessionError("a protobuf message ends inside its timestamp") from None


def _parse(name: str, buf):
    from google.protobuf.message import DecodeError

    try:
        return _message_class(name).FromString(bytes(buf))
    except DecodeError as exc:
        raise SessionError(f"cannot decode a {name} message: {exc}") from None


def _ns(msg) -> int:
    return msg.timestamp.seconds * 1_000_000_000 + msg.timestamp.nanos


def _fields(buf) -> dict[int, int | memoryview]:
    """Top-level fields of a protobuf message: number -> integer, or a view of its bytes (no copy)."""
    view = memoryview(buf)
    out: dict[int, int | memoryview] = {}
    pos, end = 0, len(view)
    while pos < end:
        tag, pos = _varint(view, pos)
        wire = tag & 7
        if wire == 0:
            out[tag >> 3], pos = _varint(view, pos)
        elif wire == 5:
            out[tag >> 3] = int.from_bytes(view[pos : pos + 4], "little")
            pos += 4
        elif wire == 1:
            out[tag >> 3] = int.from_bytes(view[pos : pos + 8], "little")
            pos += 8
        elif wire == 2:
            n, pos = _varint(view, pos)
            if pos + n > end:
                raise SessionError("a protobuf message ends inside a field")
            out[tag >> 3] = view[pos : pos + n]
            pos += n
        else:
            raise SessionError(f"a protobuf message has an unsupported wire type {wire}")
    return out


def decode_raw_image(buf) -> ros2msg.RawImage:
    """A ``foxglove.RawImage`` with its pixels as a view of ``buf``: protobuf's parser would copy them.

    Fields: 1 timestamp, 2 width, 3 height (fixed32), 4 encoding, 5 step (fixed32), 6 data, 7 frame_id.
    """
    try:
        f = _fields(buf)
        stamp = _timestamp_ns(f[1]) if isinstance(f.get(1), memoryview) else 0
    except IndexError:
        raise SessionError("a foxglove.RawImage message is cut short") from None
    return ros2msg.RawImage(stamp, _text(f, 7), int(f.get(2, 0)), int(f.get(3, 0)), _text(f, 4), False,
                            int(f.get(5, 0)), f.get(6, memoryview(b"")))


def _text(fields: dict, number: int) -> str:
    return bytes(fields.get(number, b"")).decode("utf-8", "replace")


def decode_compressed_image(buf) -> ros2msg.CompressedImage:
    m = _parse(COMPRESSED_IMAGE, buf)
    return ros2msg.CompressedImage(_ns(m), m.frame_id, m.format, memoryview(m.data))


def decode_camera_calibration(buf) -> Intrinsics:
    m = _parse(CAMERA_CALIBRATION, buf)
    if len(m.K) != 9:
        raise SessionError(f"a foxglove.CameraCalibration has {len(m.K)} K entries instead of 9")
    k = list(m.K)
    return Intrinsics(
        width=m.width, height=m.height, fx=k[0], fy=k[4], cx=k[2], cy=k[5],
        distortion=list(m.D), model=m.distortion_model or "plumb_bob",
    )


def _timestamped(name: str, stamp_ns: int, frame_id: str, **fields):
    msg = _message_class(name)(frame_id=frame_id, **fields)
    sec, nanos = divmod(int(stamp_ns), 1_000_000_000)
    msg.timestamp.seconds, msg.timestamp.nanos = sec, nanos
    return msg.SerializeToString()


def encode_raw_image(stamp_ns: int, frame_id: str, width: int, height: int, encoding: str, step: int, data) -> bytes:
    return _timestamped(RAW_IMAGE, stamp_ns, frame_id, width=width, height=height, encoding=encoding,
                        step=step, data=bytes(data))


def encode_compressed_image(stamp_ns: int, frame_id: str, fmt: str, data) -> bytes:
    return _timestamped(COMPRESSED_IMAGE, stamp_ns, frame_id, format=fmt, data=bytes(data))


def encode_camera_calibration(stamp_ns: int, frame_id: str, intrinsics: Intrinsics) -> bytes:
    k = intrinsics.matrix()
    p = [*k[0], 0.0, *k[1], 0.0, *k[2], 0.0]
    return _timestamped(
        CAMERA_CALIBRATION, stamp_ns, frame_id, width=intrinsics.width, height=intrinsics.height,
        distortion_model=intrinsics.model, D=list(intrinsics.distortion), K=list(k.ravel()),
        R=[1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], P=p,
    )
