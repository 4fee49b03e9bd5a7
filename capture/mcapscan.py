"""A forward scan of an MCAP file that survives truncation and hands out message bytes cheaply.

Why not mcap's own readers: the seeking reader needs the summary a truncated file has lost, and the
stream reader drops a chunk cut in half and copies every message several times. This scan walks the
data section once over a memory map, keeps for each message only where it is (chunk, offset, length)
and the cheap per-message facts the caller asks for (the header stamp), and reads messages back later
chunk by chunk. A cut chunk still gives the messages that lie wholly before the cut (uncompressed,
lz4 and, where its blocks are complete, zstd). Record layouts: https://mcap.dev/spec.
"""

from __future__ import annotations

import contextlib
import mmap
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator

from synergrasp.errors import SessionError

MAGIC = b"\x89MCAP0\r\n"

OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x02, 0x03, 0x04, 0x05, 0x06
OP_METADATA, OP_DATA_END = 0x0C, 0x0F


@dataclass
class Schema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class Channel:
    id: int
    topic: str
    message_encoding: str
    schema: Schema | None
    metadata: dict


@dataclass
class MessageRef:
    """Where one message lies: ``chunk`` index (-1 outside chunks), byte offset and length of its data."""

    channel_id: int
    log_time: int
    stamp_ns: int
    chunk: int
    offset: int
    length: int


@dataclass
class _Chunk:
    offset: int          # file offset of the (possibly compressed) records
    length: int          # bytes present in the file (less than recorded when cut)
    compression: str
    uncompressed_size: int
    cut: bool


@dataclass
class McapScan:
    """What a scan found; ``truncated`` describes the cut (None for a complete file)."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: dict[str, dict] = field(default_factory=dict)
    messages: dict[int, list[MessageRef]] = field(default_factory=dict)
    truncated: str | None = None


StampFn = Callable[[Channel, memoryview], int | None]


def _string(buf, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    return bytes(buf[pos + 4 : pos + 4 + n]).decode("utf-8", "replace"), pos + 4 + n


def _map(buf, pos: int) -> tuple[dict, int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    end = pos + 4 + n
    pos += 4
    out = {}
    while pos < end:
        key, pos = _string(buf, pos)
        value, pos = _string(buf, pos)
        out[key] = value
    return out, end


class McapFile:
    """A memory-mapped MCAP file: :meth:`scan` once, then :meth:`read` the messages you need."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._chunks: list[_Chunk] = []
        self._cache: dict[int, bytearray] = {}  # the last two chunks read: colour and depth may straddle
        try:
            self._fh = open(self.path, "rb")
        except FileNotFoundError:
            raise SessionError(f"no such session file: {self.path}") from None
        except IsADirectoryError:
            raise SessionError(f"{self.path} is a directory, not an MCAP session file") from None
        size = self.path.stat().st_size
        if size < len(MAGIC):
            self._fh.close()
            raise SessionError(f"{self.path} is not an MCAP file ({size} bytes)")
        self._mm = mmap.mmap(self._fh.fileno(), 0, access=mmap.ACCESS_READ)
        if self._mm[: len(MAGIC)] != MAGIC:
            self.close()
            raise SessionError(f"{self.path} is not an MCAP file (bad magic)")

    def close(self) -> None:
        self._cache.clear()
        with contextlib.suppress(BufferError):  # a view still held by an exception in flight: GC closes it
            self._mm.close()
        self._fh.close()

    def scan(self, stamp: StampFn) -> McapScan:
        """Walk the data section; ``stamp(channel, data)`` gives a message's stamp, or None to skip it."""
        out = McapScan()
        mm, size = self._mm, len(self._mm)
        pos = len(MAGIC)
        while True:
            if pos + 9 > size:
                out.truncated = f"the file ends at byte {size} without its closing records"
                break
            opcode, length = struct.unpack_from("<BQ", mm, pos)
            body = pos + 9
            if opcode == OP_CHUNK:
                if not self._scan_chunk(out, body, min(length, size - body), body + length > size, stamp):
                    out.truncated = f"the file is cut at byte {size}, inside a chunk"
                    break
            elif body + length > size:
                out.truncated = f"the file is cut at byte {size}, inside a record"
                break
            elif opcode in (OP_DATA_END, OP_FOOTER):
                break
            else:
                self._record(out, opcode, mm, body, length, -1, stamp)
            pos = body + length
        return out

    def _scan_chunk(self, out: McapScan, body: int, avail: int, cut: bool, stamp: StampFn) -> bool:
        mm = self._mm
        header = 8 + 8 + 8 + 4
        if avail < header + 4:
            return False
        (uncompressed_size,) = struct.unpack_from("<Q", mm, body + 16)
        compression, pos = _string(mm, body + header)
        if pos + 8 > body + avail:
            return False
        (data_len,) = struct.unpack_from("<Q", mm, pos)
        data_off = pos + 8
        present = min(data_len, body + avail - data_off)
        cut = cut or present < data_len
        chunk = _Chunk(data_off, present, compression, uncompressed_size, cut)
        index = len(self._chunks)
        self._chunks.append(chunk)
        if compression == "":
            with memoryview(mm) as mv, mv[data_off : data_off + present] as data:
                self._walk_chunk(out, data, index, stamp)  # in place: no copy of the pixels
        else:
            self._walk_chunk(out, self._chunk_data(index), index, stamp)
        return not cut

    def _walk_chunk(self, out: McapScan, data, index: int, stamp: StampFn) -> None:
        pos, end = 0, len(data)
        while pos + 9 <= end:
            opcode, length = struct.unpack_from("<BQ", data, pos)
            if pos + 9 + length > end:
                break
            self._record(out, opcode, data, pos + 9, length, index, stamp)
            pos += 9 + length

    def _record(self, out: McapScan, opcode: int, buf, pos: int, length: int, chunk: int, stamp: StampFn) -> None:
        if opcode == OP_MESSAGE:
            channel_id, _seq, log_time = struct.unpack_from("<HIQ", buf, pos)
            channel = out.channels.get(channel_id)
            if channel is None:
                return
            start, n = pos + 22, length - 22
            with memoryview(buf)[start : start + n] as view:
                value = stamp(channel, view)
            if value is not None:
                out.messages.setdefault(channel_id, []).append(MessageRef(channel_id, log_time, value, chunk, start, n))
        elif opcode == OP_SCHEMA:
            (schema_id,) = struct.unpack_from("<H", buf, pos)
            name, p = _string(buf, pos + 2)
            encoding, p = _string(buf, p)
            (n,) = struct.unpack_from("<I", buf, p)
            out.schemas[schema_id] = Schema(schema_id, name, encoding, bytes(buf[p + 4 : p + 4 + n]))
        elif opcode == OP_CHANNEL:
            channel_id, schema_id = struct.unpack_from("<HH", buf, pos)
            topic, p = _string(buf, pos + 4)
            encoding, p = _string(buf, p)
            meta, _ = _map(buf, p)
            out.channels[channel_id] = Channel(channel_id, topic, encoding, out.schemas.get(schema_id), meta)
        elif opcode == OP_METADATA:
            name, p = _string(buf, pos)
            out.metadata[name], _ = _map(buf, p)

    def _chunk_data(self, index: int) -> bytearray:
        """The uncompressed records of a chunk (as far as they are present), as a writable buffer."""
        if index in self._cache:
            return self._cache[index]
        c = self._chunks[index]
        with memoryview(self._mm) as mv, mv[c.offset : c.offset + c.length] as raw:
            if c.compression == "":
                data = bytearray(raw)
            elif c.compression == "lz4":
                import lz4.frame

                try:
                    if c.cut:
                        data = bytearray(lz4.frame.LZ4FrameDecompressor().decompress(raw))
                    else:
                        data = lz4.frame.decompress(raw, return_bytearray=True)
                except RuntimeError as exc:
                    raise SessionError(f"a corrupt lz4 chunk in {self.path.name}: {exc}") from None
            elif c.compression == "zstd":
                import zstandard

                try:
                    if c.cut:
                        data = bytearray(zstandard.ZstdDecompressor().decompressobj().decompress(raw))
                    else:
                        data = bytearray(zstandard.ZstdDecompressor().decompress(raw, max_output_size=c.uncompressed_size))
                except zstandard.ZstdError as exc:
                    raise SessionError(f"a corrupt zstd chunk in {self.path.name}: {exc}") from None
            else:
                raise SessionError(f"{self.path.name} uses an unknown chunk compression {c.compression!r}")
        if len(self._cache) >= 2:
            del self._cache[next(iter(self._cache))]
        self._cache[index] = data
        return data

    def forget(self) -> None:
        """Drop the cached chunks, so that a new pass never sees pixels a caller changed in place."""
        self._cache.clear()

    def read(self, refs: list[MessageRef]) -> Iterator[memoryview]:
        """The data of each message, in the order given (fastest in file order); views stay valid."""
        for ref in refs:
            if ref.chunk < 0:
                with memoryview(self._mm) as mv:
                    yield memoryview(bytearray(mv[ref.offset : ref.offset + ref.length]))
            else:
                data = self._chunk_data(ref.chunk)
                yield memoryview(data)[ref.offset : ref.offset + ref.length]
