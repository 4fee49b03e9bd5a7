"""ROS 2 image and camera-info messages: their ``ros2msg`` schema text and a fast CDR codec.

The generic CDR codec of mcap-ros2-support walks a big ``uint8[] data`` field in pure Python; these
messages have a fixed, simple layout, so this module reads and writes them with ``struct`` and hands
the pixel bytes over without copying. Layout (little-endian CDR, XCDR1; alignment counts from the end
of the 4-byte encapsulation header): ``header`` (``int32 sec``, ``uint32 nanosec``, ``string
frame_id``), then the message's fields in declaration order; a string is ``uint32`` length including
its NUL, then the bytes; a sequence is ``uint32`` count, then its elements, each aligned to its size.
Tests check the output against mcap-ros2-support's own decoder.
"""

from __future__ import annotations

import contextlib
import struct
from dataclasses import dataclass

import numpy as np

from synergrasp.capture.camera import Intrinsics
from synergrasp.errors import SessionError

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"

_SEPARATOR = "=" * 80 + "\n"
_HEADER = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
_TIME = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
_ROI = (
    "MSG: sensor_msgs/RegionOfInterest\nuint32 x_offset\nuint32 y_offset\nuint32 height\n"
    "uint32 width\nbool do_rectify\n"
)

# The message definitions as ROS 2 bags store them: the message, then each dependency after a rule.
SCHEMAS = {
    IMAGE: (
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\n"
        "uint32 step\nuint8[] data\n" + _SEPARATOR + _HEADER + _SEPARATOR + _TIME
    ),
    COMPRESSED_IMAGE: (
        "std_msgs/Header header\nstring format\nuint8[] data\n" + _SEPARATOR + _HEADER + _SEPARATOR + _TIME
    ),
    CAMERA_INFO: (
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\n"
        "float64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\n"
        "RegionOfInterest roi\n" + _SEPARATOR + _HEADER + _SEPARATOR + _TIME + _SEPARATOR + _ROI
    ),
}

_ENCAPSULATION_LE = b"\x00\x01\x00\x00"
_ENCAPSULATION_BE = b"\x00\x00\x00\x00"


@dataclass
class RawImage:
    """An uncompressed image message; ``data`` is a view of the message bytes (no copy)."""

    stamp_ns: int
    frame_id: str
    width: int
    height: int
    encoding: str
    is_bigendian: bool
    step: int
    data: memoryview


@dataclass
class CompressedImage:
    """A compressed image message; ``format`` as recorded (e.g. ``"jpeg"``, ``"rgb8; png compressed"``)."""

    stamp_ns: int
    frame_id: str
    format: str
    data: memoryview


class _Cursor:
    """Reads CDR fields from a buffer; offsets count from the start of the CDR payload."""

    __slots__ = ("buf", "pos", "end")

    def __init__(self, buf: memoryview):
        if len(buf) < 4:
            raise SessionError("a CDR message is shorter than its encapsulation header")
        if bytes(buf[:2]) == _ENCAPSULATION_BE[:2]:
            raise SessionError("big-endian CDR messages are not supported")
        self.buf = buf
        self.pos = 4
        self.end = len(buf)

    def _align(self, size: int) -> None:
        self.pos += -(self.pos - 4) % size

    def u32(self) -> int:
        self._align(4)
        (value,) = struct.unpack_from("<I", self.buf, self.pos)
        self.pos += 4
        return value

    def u8(self) -> int:
        value = self.buf[self.pos]
        self.pos += 1
        return value

    def stamp(self) -> int:
        sec, nanosec = struct.unpack_from("<iI", self.buf, self.pos)
        self.pos += 8
        return sec * 1_000_000_000 + nanosec

    def string(self) -> str:
        n = self.u32()
        text = bytes(self.buf[self.pos : self.pos + n]).rstrip(b"\x00").decode("utf-8", "replace")
        self.pos += n
        return text

    def doubles(self, n: int) -> np.ndarray:
        self._align(8)
        out = np.frombuffer(self.buf, dtype="<f8", count=n, offset=self.pos).astype(float)
        self.pos += 8 * n
        return out

    def blob(self) -> memoryview:
        n = self.u32()
        if self.pos + n > self.end:
            raise SessionError("a CDR message ends inside its data field")
        view = self.buf[self.pos : self.pos + n]
        self.pos += n
        return view


@contextlib.contextmanager
def _malformed(name: str):
    """Turn a read past the end of a short or corrupt message into a one-line SessionError."""
    try:
        yield
    except (struct.error, IndexError, ValueError) as exc:
        raise SessionError(f"a malformed {name} message ({exc})") from None


def stamp_of(buf) -> int:
    """The header stamp (ns) of any message that starts with ``std_msgs/Header``, cheaply."""
    with _malformed("ROS 2"):
        sec, nanosec = struct.unpack_from("<iI", buf, 4)
    return sec * 1_000_000_000 + nanosec


def decode_image(buf: memoryview) -> RawImage:
    with _malformed(IMAGE):
        c = _Cursor(buf)
        stamp = c.stamp()
        frame_id = c.string()
        height, width = c.u32(), c.u32()
        encoding = c.string()
        is_bigendian = bool(c.u8())
        step = c.u32()
        return RawImage(stamp, frame_id, width, height, encoding, is_bigendian, step, c.blob())


def decode_compressed_image(buf: memoryview) -> CompressedImage:
    with _malformed(COMPRESSED_IMAGE):
        c = _Cursor(buf)
        stamp = c.stamp()
        frame_id = c.string()
        fmt = c.string()
        return CompressedImage(stamp, frame_id, fmt, c.blob())


def frame_of(buf) -> str:
    """The header frame id of any message that starts with ``std_msgs/Header``."""
    with _malformed("ROS 2"):
        c = _Cursor(memoryview(buf))
        c.stamp()
        return c.string()


def decode_camera_info(buf: memoryview) -> Intrinsics:
    with _malformed(CAMERA_INFO):
        c = _Cursor(buf)
        c.stamp()
        c.string()
        height, width = c.u32(), c.u32()
        model = c.string() or "plumb_bob"
        d = c.doubles(c.u32())
        k = c.doubles(9)
    return Intrinsics(width=width, height=height, fx=k[0], fy=k[4], cx=k[2], cy=k[5], distortion=d, model=model)


class _Builder:
    """Appends CDR fields; alignment counts from the end of the encapsulation header."""

    __slots__ = ("parts", "size")

    def __init__(self):
        self.parts: list = [_ENCAPSULATION_LE]
        self.size = 0

    def _pad(self, align: int) -> None:
        pad = -self.size % align
        if pad:
            self.parts.append(b"\x00" * pad)
            self.size += pad

    def raw(self, data) -> None:
        self.parts.append(data)
        self.size += len(data)

    def u32(self, value: int) -> None:
        self._pad(4)
        self.raw(struct.pack("<I", value))

    def u8(self, value: int) -> None:
        self.raw(struct.pack("<B", value))

    def stamp(self, stamp_ns: int) -> None:
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        self.raw(struct.pack("<iI", sec, nanosec))

    def string(self, text: str) -> None:
        data = text.encode("utf-8") + b"\x00"
        self.u32(len(data))
        self.raw(data)

    def doubles(self, values) -> None:
        self._pad(8)
        self.raw(np.asarray(values, dtype="<f8").tobytes())

    def blob(self, data) -> None:
        data = memoryview(data).cast("B")  # arrays count bytes, not rows
        self.u32(len(data))
        self.raw(data)

    def bytes(self) -> bytes:
        return b"".join(self.parts)


def encode_image(stamp_ns: int, frame_id: str, width: int, height: int, encoding: str, step: int, data) -> bytes:
    """CDR bytes of a ``sensor_msgs/msg/Image``; ``data`` is any buffer of ``height * step`` bytes."""
    b = _Builder()
    b.stamp(stamp_ns)
    b.string(frame_id)
    b.u32(height)
    b.u32(width)
    b.string(encoding)
    b.u8(0)
    b.u32(step)
    b.blob(data)
    return b.bytes()


def encode_compressed_image(stamp_ns: int, frame_id: str, fmt: str, data) -> bytes:
    b = _Builder()
    b.stamp(stamp_ns)
    b.string(frame_id)
    b.string(fmt)
    b.blob(data)
    return b.bytes()


def encode_camera_info(stamp_ns: int, frame_id: str, intrinsics: Intrinsics) -> bytes:
    """CDR bytes of a ``sensor_msgs/msg/CameraInfo`` for a monocular camera (R = I, P = [K | 0])."""
    k = intrinsics.matrix()
    p = np.hstack([k, np.zeros((3, 1))])
    b = _Builder()
    b.stamp(stamp_ns)
    b.string(frame_id)
    b.u32(intrinsics.height)
    b.u32(intrinsics.width)
    b.string(intrinsics.model)
    b.u32(len(intrinsics.distortion))
    b.doubles(intrinsics.distortion)
    b.doubles(k.ravel())
    b.doubles(np.eye(3).ravel())
    b.doubles(p.ravel())
    for value in (0, 0, 0, 0, 0, 0):  # binning_x, binning_y, roi x_offset, y_offset, height, width
        b.u32(value)
    b.u8(0)  # roi.do_rectify
    return b.bytes()
