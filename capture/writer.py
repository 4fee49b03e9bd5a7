"""Writing RGB-D sessions as MCAP: the generator's output and the way to convert one's own recordings.

Each :meth:`SessionWriter.write` adds one colour image, one depth image registered to it and one camera
info, all stamped with the same time. Profiles: ``ros2`` (``sensor_msgs/msg/Image`` /
``CompressedImage`` / ``CameraInfo`` in CDR, ``ros2msg`` schemas as ROS 2 bags store them) and
``foxglove`` (``foxglove.RawImage`` / ``CompressedImage`` / ``CameraCalibration`` in protobuf). The
``synergrasp.session`` metadata record is written first, so a truncated file keeps it. The file appears
whole at the end or not at all.

Chunk compression is chosen by measurement (``synergrasp bench capture``: 300 sensor-like 640×480
frames, rgb8 + 16UC1, open + decode of every frame to numpy, 2 cores shared with other jobs):

==========  ==============  =====================  ========
chunks      read frames/s   read, machine loaded   file MB
==========  ==============  =====================  ========
none        1590            720                    461
lz4          660            240                    413
zstd         230            140                    317
==========  ==============  =====================  ========

Camera noise leaves lz4 little to find (11 % smaller) for 2.4× the read time, and zstd's 31 % cost
7×; reading speed is what the tracker's end-to-end budget needs, so files are written uncompressed
by default (``compression="zstd"`` for archiving). Chunks of 1 MiB (about one image each) wrote
fastest. Writing runs at 150–240 frames/s on a quiet machine.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np

from synergrasp.atomic import atomic_path
from synergrasp.capture import encodings, foxglove, ros2msg
from synergrasp.capture.camera import Intrinsics
from synergrasp.errors import SessionError

METADATA_NAME = "synergrasp.session"
DEFAULT_TOPICS = {
    "color": "/camera/color/image_raw",
    "depth": "/camera/aligned_depth_to_color/image_raw",
    "info": "/camera/color/camera_info",
}
COMPRESSED_SUFFIX = "/compressed"
PROFILES = ("ros2", "foxglove")
COMPRESSIONS = ("lz4", "zstd", "none")
DEFAULT_COMPRESSION = "none"
CHUNK_SIZE = 1024 * 1024


class SessionWriter:
    """Context manager writing one session file; see the module docstring for the format."""

    def __init__(
        self,
        path,
        intrinsics: Intrinsics,
        *,
        metadata: dict | None = None,
        profile: str = "ros2",
        color_encoding: str = "rgb8",
        depth_encoding: str = "16UC1",
        compression: str = DEFAULT_COMPRESSION,
        topics: dict | None = None,
        frame_id: str = "camera_color_optical_frame",
    ):
        from mcap.writer import CompressionType, Writer

        if profile not in PROFILES:
            raise SessionError(f"unknown session profile {profile!r} (choose ros2 or foxglove)")
        if color_encoding not in encodings.COLOR_RAW + encodings.COLOR_COMPRESSED:
            raise SessionError(f"unknown colour encoding {color_encoding!r} (supported: rgb8, bgr8, jpeg, png)")
        if depth_encoding not in encodings.DEPTH:
            raise SessionError(f"unknown depth encoding {depth_encoding!r} (supported: 16UC1, 32FC1)")
        if compression not in COMPRESSIONS:
            raise SessionError(f"unknown chunk compression {compression!r} (choose lz4, zstd or none)")
        unknown = set(topics or {}) - set(DEFAULT_TOPICS)
        if unknown:
            raise SessionError(f"unknown topic keys {sorted(unknown)} (use color, depth, info)")
        self.path = Path(path)
        self.intrinsics = intrinsics
        self.profile = profile
        self.color_encoding = color_encoding
        self.depth_encoding = depth_encoding
        self.frame_id = frame_id
        self.frames = 0
        self._compressed = color_encoding in encodings.COLOR_COMPRESSED
        self.topics = dict(DEFAULT_TOPICS)
        if self._compressed:
            self.topics["color"] += COMPRESSED_SUFFIX
        self.topics.update(topics or {})

        self._stack = contextlib.ExitStack()
        tmp = self._stack.enter_context(atomic_path(self.path))
        self._fh = self._stack.enter_context(open(tmp, "wb"))
        kind = {"lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD, "none": CompressionType.NONE}
        self._mcap = Writer(self._fh, chunk_size=CHUNK_SIZE, compression=kind[compression])
        self._mcap.start(profile="ros2" if profile == "ros2" else "", library="synergrasp")
        if profile == "ros2":
            color_schema = ros2msg.COMPRESSED_IMAGE if self._compressed else ros2msg.IMAGE
            schemas = {"color": color_schema, "depth": ros2msg.IMAGE, "info": ros2msg.CAMERA_INFO}
            ids = {
                name: self._mcap.register_schema(name, "ros2msg", ros2msg.SCHEMAS[name].encode())
                for name in dict.fromkeys(schemas.values())   # in the topics' order: the same bytes every run
            }
            message_encoding = "cdr"
        else:
            color_schema = foxglove.COMPRESSED_IMAGE if self._compressed else foxglove.RAW_IMAGE
            schemas = {"color": color_schema, "depth": foxglove.RAW_IMAGE, "info": foxglove.CAMERA_CALIBRATION}
            ids = {name: self._mcap.register_schema(name, "protobuf", foxglove.schema_data(name))
                   for name in dict.fromkeys(schemas.values())}
            message_encoding = "protobuf"
        self._channels = {
            key: self._mcap.register_channel(self.topics[key], message_encoding, ids[schemas[key]])
            for key in ("color", "depth", "info")
        }
        if metadata:
            self._mcap.add_metadata(METADATA_NAME, {str(k): str(v) for k, v in metadata.items()})

    def write(self, stamp_ns: int, color: np.ndarray, depth: np.ndarray) -> None:
        """Add one frame: colour (H, W, 3) uint8 RGB and depth (H, W) float32 m (NaN invalid), at ``stamp_ns``."""
        encodings.check_images(color, depth)
        h, w = depth.shape
        if (w, h) != (self.intrinsics.width, self.intrinsics.height):
            raise SessionError(
                f"frame is {w}x{h} but the intrinsics are for {self.intrinsics.width}x{self.intrinsics.height}"
            )
        stamp_ns = int(stamp_ns)
        ros = self.profile == "ros2"
        color_data, fmt = encodings.color_to_bytes(color, self.color_encoding)
        if self._compressed:
            encode = ros2msg.encode_compressed_image if ros else foxglove.encode_compressed_image
            color_msg = encode(stamp_ns, self.frame_id, fmt, color_data)
        else:
            encode = ros2msg.encode_image if ros else foxglove.encode_raw_image
            color_msg = encode(stamp_ns, self.frame_id, w, h, fmt, 3 * w, color_data)
        depth_data = encodings.depth_to_bytes(depth, self.depth_encoding)
        encode = ros2msg.encode_image if ros else foxglove.encode_raw_image
        depth_msg = encode(stamp_ns, self.frame_id, w, h, self.depth_encoding, depth_data.itemsize * w, depth_data)
        encode = ros2msg.encode_camera_info if ros else foxglove.encode_camera_calibration
        info_msg = encode(stamp_ns, self.frame_id, self.intrinsics)
        for key, data in (("info", info_msg), ("color", color_msg), ("depth", depth_msg)):
            self._mcap.add_message(self._channels[key], log_time=stamp_ns, data=data, publish_time=stamp_ns,
                                   sequence=self.frames)
        self.frames += 1

    def close(self) -> None:
        """Finish the file and move it into place."""
        if self._stack is None:
            return
        self._mcap.finish()
        self._fh.flush()
        stack, self._stack = self._stack, None
        stack.close()

    def abort(self) -> None:
        """Drop the file being written; the target path is left as it was."""
        if self._stack is None:
            return
        stack, self._stack = self._stack, None
        # Handing an exception to the stack makes atomic_path delete the temporary file.
        stack.__exit__(SessionError, SessionError("session writing aborted"), None)

    def __enter__(self) -> "SessionWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
