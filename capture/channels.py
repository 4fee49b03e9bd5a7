"""Finding a session's colour, depth and camera-info channels by schema, encoding and topic name.

A channel's kind comes from its schema (ROS 2 ``sensor_msgs/msg/Image`` / ``CompressedImage`` /
``CameraInfo`` in CDR, or Foxglove ``foxglove.RawImage`` / ``CompressedImage`` /
``CameraCalibration`` in protobuf); a raw image is colour or depth by the encoding of its first message.
Among the channels that fit a role, the first found of: the topic the caller names (it must exist and
fit), the default topics of docs/formats.md, the realsense-ros ≥ 4.54 names (``/camera/camera/...``), a topic
beside the colour topic (camera info), any fitting channel (raw colour before compressed; depth
registered to colour, ``aligned_depth_to_color``, before any other depth).
"""

from __future__ import annotations

from dataclasses import dataclass

from synergrasp.capture import foxglove, ros2msg
from synergrasp.capture.encodings import COLOR_READ
from synergrasp.capture.mcapscan import Channel
from synergrasp.errors import SessionError

RAW, COMPRESSED, INFO, TF = "raw", "compressed", "info", "tf"

# (schema name, message encoding) -> (kind, codec)
KINDS = {
    (ros2msg.IMAGE, "cdr"): (RAW, "ros2"),
    ("sensor_msgs/Image", "cdr"): (RAW, "ros2"),
    (ros2msg.COMPRESSED_IMAGE, "cdr"): (COMPRESSED, "ros2"),
    ("sensor_msgs/CompressedImage", "cdr"): (COMPRESSED, "ros2"),
    (ros2msg.CAMERA_INFO, "cdr"): (INFO, "ros2"),
    ("sensor_msgs/CameraInfo", "cdr"): (INFO, "ros2"),
    (foxglove.RAW_IMAGE, "protobuf"): (RAW, "foxglove"),
    (foxglove.COMPRESSED_IMAGE, "protobuf"): (COMPRESSED, "foxglove"),
    (foxglove.CAMERA_CALIBRATION, "protobuf"): (INFO, "foxglove"),
    ("tf2_msgs/msg/TFMessage", "cdr"): (TF, "ros2"),
    ("tf2_msgs/TFMessage", "cdr"): (TF, "ros2"),
}

PREFERRED = {
    "color": ["/camera/color/image_raw", "/camera/camera/color/image_raw",
              "/camera/color/image_raw/compressed", "/camera/camera/color/image_raw/compressed"],
    "depth": ["/camera/aligned_depth_to_color/image_raw", "/camera/camera/aligned_depth_to_color/image_raw"],
    "info": ["/camera/color/camera_info", "/camera/camera/color/camera_info"],
}

DEPTH_ENCODINGS = ("16uc1", "32fc1", "mono16")
ROLE_NAMES = {"color": "colour", "depth": "depth", "info": "camera-info"}


@dataclass
class Found:
    """One channel as the reader sees it: kind, codec, first message's encoding and frame, message count."""

    channel: Channel
    kind: str | None
    codec: str | None
    encoding: str | None = None
    messages: int = 0
    frame_id: str = ""

    @property
    def topic(self) -> str:
        return self.channel.topic

    @property
    def schema(self) -> str:
        return self.channel.schema.name if self.channel.schema else ""

    def role(self) -> str | None:
        """``color``, ``depth``, ``info`` or ``tf`` by schema and encoding; None for anything else."""
        if self.kind == INFO:
            return "info"
        if self.kind == TF:
            return "tf"
        enc = (self.encoding or "").lower()
        if self.kind == COMPRESSED:
            return "depth" if "compresseddepth" in enc else "color"
        if self.kind == RAW:
            if enc in DEPTH_ENCODINGS:
                return "depth"
            if enc:
                return "color"
        return None


def kind_of(channel: Channel) -> tuple[str | None, str | None]:
    name = channel.schema.name if channel.schema else ""
    return KINDS.get((name, channel.message_encoding), (None, None))


def describe(found: list[Found]) -> str:
    if not found:
        return "none"
    return ", ".join(f"{f.topic} ({f.schema or 'no schema'}, {f.messages} msgs)" for f in found)


def choose(found: list[Found], role: str, override: str | None, near: str | None = None) -> Found | None:
    """The channel for ``role``; ``override`` must name a channel that fits. ``near``: the colour topic."""
    fitting = [f for f in found if f.role() == role]
    if override is not None:
        name = ROLE_NAMES[role]
        named = [f for f in found if f.topic == override]
        if not named:
            raise SessionError(f"no channel {override!r} for {name}; channels: {describe(found)}")
        f = named[0]
        if f.role() == role:
            return f
        if role != "info" and f.kind in (RAW, COMPRESSED) and f.role() is None and not f.messages:
            raise SessionError(f"{name} channel {override} has no messages")
        if role != "info" and f.kind in (RAW, COMPRESSED):
            raise SessionError(f"channel {override} holds {f.encoding!r} images, not {name}")
        raise SessionError(f"channel {override} ({f.schema or 'no schema'}) is not a {name} channel")
    by_topic = {f.topic: f for f in fitting}
    for topic in PREFERRED[role]:
        if topic in by_topic:
            return by_topic[topic]
    if role == "info" and near is not None:
        base = near.removesuffix("/compressed").rsplit("/", 1)[0]
        if base + "/camera_info" in by_topic:
            return by_topic[base + "/camera_info"]
    if role == "color":
        # raw colour before compressed, and an encoding this reads before another raw stream (an
        # infrared ``mono8`` one, say) that would only be refused
        fitting.sort(key=lambda f: (f.kind != RAW, f.kind == RAW and (f.encoding or "").lower() not in COLOR_READ))
    if role == "depth":
        fitting.sort(key=lambda f: "aligned_depth_to_color" not in f.topic)
    return fitting[0] if fitting else None


def image_header(kind: str, codec: str, data) -> tuple[str, str]:
    """(encoding (raw) or format (compressed), frame id) of one image message."""
    if kind == RAW:
        msg = ros2msg.decode_image(data) if codec == "ros2" else foxglove.decode_raw_image(data)
        return msg.encoding, msg.frame_id
    msg = ros2msg.decode_compressed_image(data) if codec == "ros2" else foxglove.decode_compressed_image(data)
    return msg.format or "compressed", msg.frame_id
