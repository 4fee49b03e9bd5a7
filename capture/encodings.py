"""Pixel encodings of session images and their conversion to and from the arrays frames carry.

Frames carry colour as (H, W, 3) uint8 RGB and depth as (H, W) float32 metres with NaN where invalid.
In files: colour ``rgb8`` / ``bgr8`` raw, or JPEG / PNG compressed (read also: ``rgba8`` / ``bgra8``
and OpenCV's ``8UC3`` / ``8UC4`` (BGR, BGRA), as some drivers publish, and packed YUV 4:2:2,
``yuv422`` / ``uyvy`` and ``yuv422_yuy2`` / ``yuyv``, as USB cameras do); depth ``16UC1`` (millimetres,
0 = invalid; writing rounds to the nearest mm and stores depths outside 1 mm .. 65.535 m as invalid)
or ``32FC1`` (metres; NaN, ±inf and 0 read as invalid).
"""

from __future__ import annotations

import numpy as np

from synergrasp.capture._kernels import millimetres_to_metres_nb
from synergrasp.errors import SessionError

COLOR_RAW = ("rgb8", "bgr8")
#: raw colour encodings read (lower case): bytes per pixel and the OpenCV conversion to RGB (None: none)
COLOR_READ = {"rgb8": (3, None), "bgr8": (3, "COLOR_BGR2RGB"), "8uc3": (3, "COLOR_BGR2RGB"),
              "rgba8": (4, "COLOR_RGBA2RGB"), "bgra8": (4, "COLOR_BGRA2RGB"), "8uc4": (4, "COLOR_BGRA2RGB"),
              "yuv422": (2, "COLOR_YUV2RGB_UYVY"), "uyvy": (2, "COLOR_YUV2RGB_UYVY"),
              "yuv422_yuy2": (2, "COLOR_YUV2RGB_YUY2"), "yuyv": (2, "COLOR_YUV2RGB_YUY2")}
COLOR_COMPRESSED = ("jpeg", "png")
DEPTH = ("16UC1", "32FC1")


def _rows(data, height: int, step: int, row_bytes: int, what: str) -> np.ndarray:
    """The (height, row_bytes) uint8 rows of an image buffer with ``step`` bytes per row."""
    if step < row_bytes or len(data) < step * (height - 1) + row_bytes:
        raise SessionError(f"{what} image data is {len(data)} bytes, too short for its size and step")
    flat = np.frombuffer(data, dtype=np.uint8, count=min(len(data), step * height))
    if len(flat) < step * height:
        flat = np.concatenate([flat, np.zeros(step * height - len(flat), np.uint8)])
    return flat.reshape(height, step)[:, :row_bytes]


def color_from_raw(data, width: int, height: int, encoding: str, step: int) -> np.ndarray:
    """(H, W, 3) uint8 RGB from raw colour bytes of an encoding in :data:`COLOR_READ` (a view when
    already contiguous RGB)."""
    enc = encoding.lower()
    if enc not in COLOR_READ:
        raise SessionError(f"unknown colour encoding {encoding!r} (supported: {', '.join(COLOR_READ)}, jpeg, png)")
    channels, conversion = COLOR_READ[enc]
    if channels == 2 and width % 2:      # packed 4:2:2: two pixels share their chroma
        raise SessionError(f"a {encoding} image needs an even width, got {width}")
    pixels = _rows(data, height, step, width * channels, "colour").reshape(height, width, channels)
    if conversion is None:
        return pixels if pixels.flags.c_contiguous else np.ascontiguousarray(pixels)
    import cv2

    return cv2.cvtColor(np.ascontiguousarray(pixels), getattr(cv2, conversion))


def _swap_red_blue(image: np.ndarray) -> np.ndarray:
    """RGB <-> BGR as a new contiguous array (OpenCV's SIMD swap: 5x numpy's strided copy)."""
    import cv2

    return cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2BGR)


def color_from_compressed(data, fmt: str) -> np.ndarray:
    """(H, W, 3) uint8 RGB from JPEG or PNG bytes (``fmt`` as recorded, checked against the bytes)."""
    import cv2

    buf = np.frombuffer(data, dtype=np.uint8)
    if not _looks_like_image(buf):
        raise SessionError(f"unknown compressed colour format {fmt!r} (supported: jpeg, png)")
    image = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    if image is None:
        raise SessionError(f"cannot decode a compressed colour image (format {fmt!r})")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def _looks_like_image(buf: np.ndarray) -> bool:
    head = buf[:8].tobytes()
    return head.startswith(b"\xff\xd8") or head.startswith(b"\x89PNG\r\n\x1a\n")


def depth_from_raw(data, width: int, height: int, encoding: str, step: int, is_bigendian: bool = False) -> np.ndarray:
    """(H, W) float32 metres, NaN where invalid, from raw ``16UC1`` (mm) or ``32FC1`` (m) bytes."""
    enc = encoding.upper()
    if enc in ("16UC1", "MONO16"):
        rows = _rows(data, height, step, width * 2, "depth")
        mm = rows.view(">u2" if is_bigendian else "<u2")
        if is_bigendian:
            mm = mm.astype(np.uint16)
        return millimetres_to_metres_nb(mm)
    if enc == "32FC1":
        rows = _rows(data, height, step, width * 4, "depth")
        m = rows.view(">f4" if is_bigendian else "<f4").astype(np.float32)
        m[~np.isfinite(m) | (m <= 0)] = np.nan
        return m
    raise SessionError(f"unknown depth encoding {encoding!r} (supported: 16UC1, 32FC1)")


def color_to_bytes(color: np.ndarray, encoding: str) -> tuple[bytes | np.ndarray, str]:
    """Colour (H, W, 3) uint8 RGB as file bytes: (buffer, encoding or compressed format)."""
    if encoding == "rgb8":
        return np.ascontiguousarray(color), "rgb8"
    if encoding == "bgr8":
        return _swap_red_blue(color), "bgr8"
    if encoding in COLOR_COMPRESSED:
        import cv2

        ok, buf = cv2.imencode("." + ("jpg" if encoding == "jpeg" else "png"), _swap_red_blue(color))
        if not ok:
            raise SessionError(f"cannot encode a colour image as {encoding}")
        return buf, encoding
    raise SessionError(f"unknown colour encoding {encoding!r} (supported: rgb8, bgr8, jpeg, png)")


def depth_to_bytes(depth: np.ndarray, encoding: str) -> np.ndarray:
    """Depth (H, W) float32 m, NaN invalid, as the little-endian array of a ``16UC1`` or ``32FC1`` image."""
    if encoding == "16UC1":
        mm = np.rint(np.multiply(depth, 1000.0, dtype=np.float32))
        valid = (mm >= 1) & (mm <= 65535)  # False for NaN and ±inf too
        np.copyto(mm, 0, where=~valid)
        return mm.astype("<u2")
    if encoding == "32FC1":
        return np.ascontiguousarray(depth, dtype="<f4")
    raise SessionError(f"unknown depth encoding {encoding!r} (supported: 16UC1, 32FC1)")


def check_images(color: np.ndarray, depth: np.ndarray) -> None:
    """Raise a one-line SessionError unless colour is (H, W, 3) uint8 and depth (H, W) float."""
    if not isinstance(color, np.ndarray) or color.dtype != np.uint8 or color.ndim != 3 or color.shape[2] != 3:
        raise SessionError(f"colour must be an (H, W, 3) uint8 RGB array, got {_describe(color)}")
    if not isinstance(depth, np.ndarray) or depth.ndim != 2 or depth.dtype.kind != "f":
        raise SessionError(f"depth must be an (H, W) float array in metres, got {_describe(depth)}")
    if depth.shape != color.shape[:2]:
        raise SessionError(f"colour is {color.shape[1]}x{color.shape[0]} but depth is {depth.shape[1]}x{depth.shape[0]}")


def _describe(a) -> str:
    if isinstance(a, np.ndarray):
        return f"{a.dtype} array of shape {a.shape}"
    return type(a).__name__
