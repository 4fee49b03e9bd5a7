"""Reading RGB-D sessions (MCAP): channel discovery, colour/depth pairing, frames as numpy arrays.

``open_session(path)`` scans the file once (stamps and positions only; chunks are decompressed but no
image is decoded), finds the colour, depth and camera-info channels (:mod:`synergrasp.capture.channels`),
pairs colour and depth by nearest header stamp within half the colour frame period
(:mod:`synergrasp.capture.pairing`), and reads the intrinsics from the first camera info.
``frames()`` then decodes the paired images: colour (H, W, 3) uint8 RGB, depth (H, W) float32 m with
NaN where invalid, both writable arrays the caller owns.

Depth in another frame than the colour (the depth camera's own image, not aligned to colour) is
re-projected into the colour camera (:mod:`synergrasp.capture.registration`) when the session holds
the depth image's camera info and the transform between the two frames (``/tf_static`` or ``/tf``);
without them it is read as it is, with a warning and an entry in ``problems``.

Chunk CRCs are verified on every open; a damaged chunk (or a record that runs past its chunk, a
message on an undefined channel) costs only its own messages: one warning line and one entry in
``problems`` each, naming the byte offset and the frames skipped (:mod:`synergrasp.capture.mcapscan`).

A truncated file (cut anywhere, also mid-chunk) gives the frames wholly before the cut, a warning and
an entry in ``problems`` naming how many; with none it is a :class:`SessionError`, as is every other
unreadable input (no image channels, unknown encodings, colour and depth of different sizes, no camera
info and no ``intrinsics``), each with a one-line message.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from synergrasp.capture import channels as ch
from synergrasp.capture import encodings, foxglove, registration, ros2msg
from synergrasp.capture.camera import Intrinsics
from synergrasp.capture.mcapscan import Channel, McapFile, MessageRef
from synergrasp.capture.pairing import frame_period_ns, pair_nearest
from synergrasp.capture.writer import METADATA_NAME
from synergrasp.errors import SessionError

_log = logging.getLogger(__name__)

#: Messages of a dynamic transform channel (``/tf``) read for the depth camera's transform.
TF_MESSAGES_READ = 100

OPENCV_MODELS = ("plumb_bob", "rational_polynomial")  # distortion models Intrinsics applies as given


@dataclass
class Frame:
    """One paired colour/depth frame."""

    index: int          # 0-based index of the paired colour/depth frame
    t: float            # s from the first paired frame
    stamp_ns: int       # colour timestamp (ns)
    color: np.ndarray   # (H, W, 3) uint8 RGB
    depth: np.ndarray   # (H, W) float32 metres, NaN where invalid


def open_session(path, *, color_topic: str | None = None, depth_topic: str | None = None,
                 info_topic: str | None = None, intrinsics: Intrinsics | None = None,
                 log_problems: bool = True) -> "SessionReader":
    """Open a session file; topics override the discovery, ``intrinsics`` replaces its camera info.
    Damage and lost frames are kept in the reader's ``problems`` and logged as warnings (not with
    ``log_problems=False``, for a caller that reports ``problems`` itself)."""
    return SessionReader(path, color_topic=color_topic, depth_topic=depth_topic, info_topic=info_topic,
                         intrinsics=intrinsics, log_problems=log_problems)


def _ranges(values: list[int]) -> str:
    """[3, 4, 5, 9] → "3–5, 9"."""
    parts, start = [], None
    for i, v in enumerate(values):
        if start is None:
            start = v
        if i + 1 == len(values) or values[i + 1] != v + 1:
            parts.append(str(start) if start == v else f"{start}–{v}")
            start = None
    return ", ".join(parts)


def _unstamped(refs: list[MessageRef]) -> bool:
    return len(refs) > 1 and all(r.stamp_ns == refs[0].stamp_ns for r in refs)


class SessionReader:
    """An open session (context manager). See the module docstring.

    Attributes: ``path``; ``intrinsics``; ``metadata`` (the ``synergrasp.session`` record, {} if none);
    ``channels`` (one dict per channel: topic, schema, message_encoding, encoding, messages, role);
    ``frame_count`` (paired frames); ``rate_hz`` (paired frames per second, from the median stamp
    spacing); ``duration_s`` (frame_count / rate_hz); ``problems`` (unpaired images, truncation, ...).
    """

    def __init__(self, path, *, color_topic=None, depth_topic=None, info_topic=None, intrinsics=None,
                 verify_crc: bool = True, log_problems: bool = True):
        self._verify_crc = verify_crc  # False only to measure what the check costs (bench capture)
        self._log_problems = log_problems  # False: the caller reports ``problems`` itself (session info)
        self.path = Path(path)
        self._file = McapFile(self.path)
        try:
            self._open(color_topic, depth_topic, info_topic, intrinsics)
        except BaseException:
            self._file.close()
            raise

    def _warn(self, note: str) -> None:
        """A problem that costs data or accuracy: kept in ``problems`` by the caller, logged as a warning."""
        if self._log_problems:
            _log.warning("%s: %s", self.path.name, note)

    def _open(self, color_topic, depth_topic, info_topic, intrinsics) -> None:
        self.problems: list[str] = []
        found: dict[int, ch.Found] = {}

        def stamp(channel: Channel, data: memoryview) -> int | None:
            f = found.get(channel.id)
            if f is None:
                f = found[channel.id] = ch.Found(channel, *ch.kind_of(channel))
            f.messages += 1
            if f.kind is None:
                return None
            if f.kind == ch.TF:
                return 0           # a TFMessage has no header of its own
            if f.encoding is None and f.kind != ch.INFO:
                f.encoding, f.frame_id = ch.image_header(f.kind, f.codec, data)
            return ros2msg.stamp_of(data) if f.codec == "ros2" else foxglove.stamp_of(data)

        scan = self._file.scan(stamp, self._verify_crc)
        for channel in scan.channels.values():
            if channel.id not in found:
                found[channel.id] = ch.Found(channel, *ch.kind_of(channel))
        listed = sorted(found.values(), key=lambda f: f.topic)
        self.metadata: dict = dict(scan.metadata.get(METADATA_NAME, {}))

        color = ch.choose(listed, "color", color_topic)
        depth = ch.choose(listed, "depth", depth_topic)
        if color is None or depth is None:
            if scan.truncated:
                raise SessionError(f"{self.path.name} is truncated ({scan.truncated}) and holds no complete frame")
            silent = [f.topic for f in listed if f.kind in (ch.RAW, ch.COMPRESSED) and not f.messages]
            if silent:
                raise SessionError(f"{self.path.name}: image channels without messages: {', '.join(silent)}")
            missing = " and ".join(r for r, f in (("colour", color), ("depth", depth)) if f is None)
            raise SessionError(f"{self.path.name} has no {missing} image channel; channels: {ch.describe(listed)}")
        if depth.kind == ch.COMPRESSED:
            raise SessionError(f"depth channel {depth.topic} is compressed ({depth.encoding}); "
                               "only raw 16UC1 / 32FC1 depth is supported")
        info = None if intrinsics is not None and info_topic is None else ch.choose(listed, "info", info_topic, color.topic)
        roles = {color.channel.id: "color", depth.channel.id: "depth"}
        if info is not None:
            roles[info.channel.id] = "info"
        self.channels = [
            {"topic": f.topic, "schema": f.schema, "message_encoding": f.channel.message_encoding,
             "encoding": f.encoding, "messages": f.messages, "role": roles.get(f.channel.id)}
            for f in listed
        ]
        self._color, self._depth = color, depth

        self._pairs = self._pair(scan.messages.get(color.channel.id, []), scan.messages.get(depth.channel.id, []))
        self.frame_count = len(self._pairs)
        self.faults, self.truncated = scan.faults, scan.truncated
        for note in self._fault_notes(scan, color, depth, self._file.message_counts()):
            self.problems.append(note)
            self._warn(note)
        if scan.truncated:
            if self.frame_count == 0:
                raise SessionError(f"{self.path.name} is truncated ({scan.truncated}) and holds no complete frame")
            note = f"truncated: {scan.truncated}; {self.frame_count} frames before the cut are readable"
            self.problems.append(note)
            self._warn(note)
        if self.frame_count == 0:
            raise SessionError(
                f"{self.path.name} has no colour/depth pair ({color.messages} colour on {color.topic}, "
                f"{depth.messages} depth on {depth.topic})"
            )
        paired = np.array([c.stamp_ns for c, _ in self._pairs], dtype=np.int64)
        self._t0 = int(paired[0])
        self.rate_hz = 1e9 / frame_period_ns(paired)
        self.duration_s = self.frame_count / self.rate_hz

        self._registration = None
        first_color, first_depth = self._decode(*self._pairs[0])
        (h, w), (dh, dw) = first_color.shape[:2], first_depth.shape
        to_color = None
        if color.frame_id and depth.frame_id and color.frame_id != depth.frame_id:
            to_color = self._depth_to_color(scan, listed, color, depth, (dh, dw))
        if to_color is None and (h, w) != (dh, dw):
            raise SessionError(f"colour is {w}x{h} but depth is {dw}x{dh} ({color.topic}, {depth.topic})")
        self._size = (h, w)
        self.intrinsics = self._intrinsics(scan, info, intrinsics, listed, w, h)
        if to_color is not None:
            self._registration = (*to_color, self.intrinsics)

    def _depth_to_color(self, scan, listed, color, depth, depth_size) -> tuple[Intrinsics, np.ndarray] | None:
        """The depth camera's intrinsics and the transform of its frame into the colour camera's, for
        a depth image in another frame than the colour (registration.py); None, with a warning, when
        the session lacks either."""
        k_depth, info_topic = self._depth_info(scan, listed, depth)
        color_from_depth = None
        if k_depth is None:
            why = f"no camera info in frame {depth.frame_id!r}"
        elif (k_depth.height, k_depth.width) != depth_size:
            why = f"its camera info {info_topic} is for {k_depth.width}x{k_depth.height}"
        else:
            color_from_depth = registration.chain_transform(self._transforms(scan, listed), color.frame_id, depth.frame_id)
            why = f"no transform (/tf_static, /tf) between {depth.frame_id!r} and {color.frame_id!r}"
        if color_from_depth is None:
            note = (f"depth {depth.topic} is in frame {depth.frame_id!r}, colour {color.topic} in {color.frame_id!r}, and "
                    f"it cannot be registered to the colour image ({why}): read as if it were, 3-D positions are off "
                    f"by the two cameras' offset (record depth aligned to colour, e.g. realsense-ros align_depth.enable)")
            self.problems.append(note)
            self._warn(note)
            return None
        offset = np.linalg.norm(color_from_depth[:3, 3]) * 1e3
        self.problems.append(f"depth {depth.topic} (frame {depth.frame_id!r}) registered to the colour image with "
                             f"{info_topic} and the transform to {color.frame_id!r} ({offset:.1f} mm apart)")
        return k_depth, color_from_depth

    def _transforms(self, scan, listed) -> list[tuple[str, str, np.ndarray]]:
        """Every (parent, child, T) of the session's transform channels."""
        out = []
        for f in listed:
            if f.kind == ch.TF and f.channel.schema is not None:
                refs = scan.messages.get(f.channel.id, [])
                # /tf may carry a robot's transforms at a high rate: a camera's rig is static, and
                # its first messages hold it
                for data in self._file.read(refs if "static" in f.topic else refs[:TF_MESSAGES_READ]):
                    out += registration.decode_tf(data, f.channel.schema.name, f.channel.schema.data)
        return out

    def _depth_info(self, scan, listed, depth) -> tuple[Intrinsics | None, str]:
        """The camera info of the depth image: the channel beside its topic, else one in its frame."""
        infos = [f for f in listed if f.kind == ch.INFO and f.codec == "ros2" and scan.messages.get(f.channel.id)]
        beside = depth.topic.rsplit("/", 1)[0] + "/camera_info"
        infos.sort(key=lambda f: f.topic != beside)
        for f in infos:
            (data,) = self._file.read(scan.messages[f.channel.id][:1])
            if f.topic == beside or ros2msg.frame_of(data) == depth.frame_id:
                return ros2msg.decode_camera_info(data), f.topic
        return None, ""

    def _pair(self, color_refs: list[MessageRef], depth_refs: list[MessageRef]) -> list[tuple[MessageRef, MessageRef]]:
        """Colour and depth messages paired by nearest stamp within half the colour frame period."""
        if _unstamped(color_refs) or _unstamped(depth_refs):
            for ref in color_refs + depth_refs:
                ref.stamp_ns = ref.log_time
            self.problems.append("the images carry no header stamps (all equal): paired and timed by log time")
        color_refs = sorted(color_refs, key=lambda r: r.stamp_ns)
        depth_refs = sorted(depth_refs, key=lambda r: r.stamp_ns)
        c_ns = np.array([r.stamp_ns for r in color_refs], dtype=np.int64)
        d_ns = np.array([r.stamp_ns for r in depth_refs], dtype=np.int64)
        period = frame_period_ns(c_ns)
        ci, di = pair_nearest(c_ns, d_ns, period / 2)
        if len(c_ns) > len(ci) or len(d_ns) > len(di):
            self.problems.append(
                f"{len(c_ns) - len(ci)} colour and {len(d_ns) - len(di)} depth images have no partner "
                f"within half a frame period ({period / 2e6:.1f} ms)"
            )
        return [(color_refs[i], depth_refs[j]) for i, j in zip(ci, di)]

    @staticmethod
    def _fault_notes(scan, color, depth, counts: dict[int, int] | None) -> list[str]:
        """One line per fault of the scan, naming the images (and, by sequence number, the frames) it cost,
        and one for images missing from the colour/depth sequence numbers, or from the counts of the
        file's statistics (``counts``), without a fault to explain them."""
        ids = {color.channel.id: "colour", depth.channel.id: "depth"}
        notes = []
        explained = {i: set() for i in ids}
        for fault in scan.faults:
            cost = []
            for cid, seqs in fault.skipped.items():
                role = ids.get(cid, scan.channels[cid].topic if cid in scan.channels else f"channel {cid}")
                cost.append(f"{len(seqs)} {role} messages")
                # a message on an undefined channel may be any image's: it explains a gap in either
                for explains in ([cid] if cid in scan.channels else ids):
                    explained.get(explains, set()).update(seqs)
            frames = sorted({q for cid in ids for q in fault.skipped.get(cid, [])})
            text = fault.text + ": skipped " + (", ".join(cost) or "no message")
            if frames:
                text += f" (frames {_ranges(frames)})"
            if fault.rest_lost:
                text += ", and whatever followed it there"
            notes.append(text)
        for cid, role in ids.items():
            seen = scan.sequences.get(cid, [])
            if len(seen) < 2 or any(b <= a for a, b in zip(seen, seen[1:])):
                continue  # sequence numbers not counting up: they cannot tell what is missing
            missing = sorted(set(range(seen[0], seen[-1] + 1)) - set(seen) - explained[cid])
            if missing:
                notes.append(f"{len(missing)} {role} images missing from the sequence (frames {_ranges(missing)})"
                             + (" after the damage above" if scan.faults else ""))
        for cid, role in ids.items():
            read = len(scan.sequences.get(cid, [])) + len(explained[cid])
            stated = (counts or {}).get(cid)
            if stated is not None and stated > read and not scan.truncated:
                seen = scan.sequences.get(cid, [])
                gaps = len(set(range(seen[0], seen[-1] + 1)) - set(seen) - explained[cid]) if len(seen) > 1 else 0
                if stated - read > gaps:
                    notes.append(f"{stated - read - gaps} more {role} images than found are counted in the file's "
                                 f"statistics ({stated}): lost" + (" after the damage above" if scan.faults else ""))
        return notes

    def _intrinsics(self, scan, info, given: Intrinsics | None, listed, w: int, h: int) -> Intrinsics:
        if given is not None:
            if given.width == 0 and given.height == 0:
                given = dataclasses.replace(given, width=w, height=h)
            if (given.width, given.height) != (w, h):
                raise SessionError(f"the given intrinsics are for {given.width}x{given.height}, the images are {w}x{h}")
            return given
        refs = scan.messages.get(info.channel.id, []) if info is not None else []
        if not refs:
            what = f"camera info channel {info.topic} has no messages" if info is not None else "no camera info channel"
            raise SessionError(f"{self.path.name}: {what}; pass intrinsics (--intrinsics fx,fy,cx,cy); "
                               f"channels: {ch.describe(listed)}")
        (data,) = self._file.read(refs[:1])
        decode = ros2msg.decode_camera_info if info.codec == "ros2" else foxglove.decode_camera_calibration
        k = decode(data)
        if k.fx <= 0 or k.fy <= 0:
            raise SessionError(f"camera info on {info.topic} is uncalibrated (fx={k.fx}, fy={k.fy}); pass --intrinsics")
        if (k.width, k.height) != (w, h):
            raise SessionError(f"camera info on {info.topic} is for {k.width}x{k.height}, the images are {w}x{h}")
        if k.distorted and k.model not in OPENCV_MODELS:
            self.problems.append(f"distortion model {k.model!r} is not OpenCV's pinhole model: "
                                 "projections apply its coefficients as plumb_bob / rational_polynomial")
        return k

    def _decode(self, color_ref: MessageRef, depth_ref: MessageRef) -> tuple[np.ndarray, np.ndarray]:
        c_data, d_data = self._file.read([color_ref, depth_ref])
        color, depth = self._color, self._depth
        if color.kind == ch.RAW:
            m = ros2msg.decode_image(c_data) if color.codec == "ros2" else foxglove.decode_raw_image(c_data)
            rgb = encodings.color_from_raw(m.data, m.width, m.height, m.encoding, m.step)
        else:
            m = ros2msg.decode_compressed_image(c_data) if color.codec == "ros2" else foxglove.decode_compressed_image(c_data)
            rgb = encodings.color_from_compressed(m.data, m.format)
        if not rgb.flags.writeable:
            rgb = rgb.copy()
        m = ros2msg.decode_image(d_data) if depth.codec == "ros2" else foxglove.decode_raw_image(d_data)
        depth_m = encodings.depth_from_raw(m.data, m.width, m.height, m.encoding, m.step, m.is_bigendian)
        if self._registration is not None:
            depth_m = registration.register_depth(depth_m, *self._registration)
        return rgb, depth_m

    def frames(self, start: int = 0, stop: int | None = None) -> Iterator[Frame]:
        """The paired frames ``start`` .. ``stop - 1`` in time order."""
        self._file.forget()
        for index in range(*slice(start, stop).indices(self.frame_count)):
            color_ref, depth_ref = self._pairs[index]
            color, depth = self._decode(color_ref, depth_ref)
            if color.shape[:2] != self._size or depth.shape != self._size:
                raise SessionError(f"frame {index} is {color.shape[1]}x{color.shape[0]} / {depth.shape[1]}x"
                                   f"{depth.shape[0]}, the session started at {self._size[1]}x{self._size[0]}")
            yield Frame(index, (color_ref.stamp_ns - self._t0) / 1e9, color_ref.stamp_ns, color, depth)

    def verify(self):
        """The whole-file checks beyond the chunk CRCs every open verifies (data-section and summary
        CRCs): a list of :class:`synergrasp.capture.mcapscan.Fault`."""
        return self._file.verify()

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> "SessionReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
