"""A forward scan of an MCAP file that survives truncation and hands out message bytes cheaply.

Why not mcap's own readers: the seeking reader needs the summary a truncated file has lost, and the
stream reader drops a chunk cut in half and copies every message several times. This scan walks the
data section once over a memory map, keeps for each message only where it is (chunk, offset, length)
and the cheap per-message facts the caller asks for (the header stamp), and reads messages back later
chunk by chunk. A cut chunk still gives the messages that lie wholly before the cut (uncompressed,
lz4 and, where its blocks are complete, zstd). Record layouts: https://mcap.dev/spec.

Integrity: each chunk's CRC (of its uncompressed records, when the writer stored one) is checked as
the chunk is walked (ISA-L's CRC-32 through ``isal``, else ``zlib.crc32``; its cost is in
``synergrasp bench capture``). A chunk that fails
it gives none of its messages; a record whose length runs past its chunk, a message on a channel id
no Channel record defines, and a record length that runs past the end of a file that ends properly
with its footer (corruption, not a cut) are faults too. Each fault is a :class:`Fault` naming its
byte offset and the messages it cost; :meth:`McapFile.verify` adds the data-section and summary CRCs.
"""

from __future__ import annotations

import contextlib
import mmap
import struct

try:  # ISA-L's CRC-32 (the same polynomial as zlib's) is several times faster on large chunks
    from isal.isal_zlib import crc32
except ImportError:  # a platform without its wheel
    from zlib import crc32
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator

from synergrasp.errors import SessionError

MAGIC = b"\x89MCAP0\r\n"

OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_STATISTICS, OP_METADATA, OP_DATA_END = 0x0B, 0x0C, 0x0F
_KNOWN_OPCODES = frozenset(range(0x01, 0x10))
FOOTER_SIZE = 9 + 8 + 8 + 4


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
class Fault:
    """Damage a scan found: ``kind`` (crc, length, channel), the byte ``offset`` of the damaged record,
    what is wrong (``text``), and the messages it cost: ``skipped`` {channel id: [sequence, ...]} of
    messages seen but dropped, ``rest_lost`` when records after the damage could not be walked."""

    kind: str
    offset: int
    text: str
    skipped: dict[int, list[int]] = field(default_factory=dict)
    rest_lost: bool = False


@dataclass
class McapScan:
    """What a scan found; ``truncated`` describes the cut (None for a complete file); ``faults`` the damage."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: dict[str, dict] = field(default_factory=dict)
    messages: dict[int, list[MessageRef]] = field(default_factory=dict)
    sequences: dict[int, list[int]] = field(default_factory=dict)
    truncated: str | None = None
    faults: list[Fault] = field(default_factory=list)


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

    def ends_properly(self) -> bool:
        """Whether the file ends with a footer and the closing magic (a complete file, not a cut one)."""
        mm, size = self._mm, len(self._mm)
        return size >= len(MAGIC) + FOOTER_SIZE + len(MAGIC) and mm[size - len(MAGIC):] == MAGIC \
            and mm[size - len(MAGIC) - FOOTER_SIZE] == OP_FOOTER

    def scan(self, stamp: StampFn, verify_crc: bool = True) -> McapScan:
        """Walk the data section; ``stamp(channel, data)`` gives a message's stamp, or None to skip it.

        verify_crc: check each chunk's CRC (False only to measure what the check costs)."""
        out = McapScan()
        mm, size = self._mm, len(self._mm)
        complete = self.ends_properly()
        self._unknown: dict[int, Fault] = {}
        pos = len(MAGIC)
        while True:
            if pos + 9 > size:
                out.truncated = f"the file ends at byte {size} without its closing records"
                break
            opcode, length = struct.unpack_from("<BQ", mm, pos)
            body = pos + 9
            if body + length > size and complete:
                length = self._corrupt_length(out, pos, opcode, length)
                if length is None:
                    break
            if opcode == OP_CHUNK:
                if not self._scan_chunk(out, pos, min(length, size - body), body + length > size, stamp, verify_crc):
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
        out.faults.extend(self._unknown.values())
        return out

    def _corrupt_length(self, out: McapScan, pos: int, opcode: int, length: int) -> int | None:
        """A record at ``pos`` claims to run past the end of a complete file: its length is corrupt.

        A chunk's true length follows from its own header; when that lands on a plausible record the
        scan goes on there, else the rest of the data section is lost."""
        mm, size = self._mm, len(self._mm)
        text = f"record (opcode 0x{opcode:02x}) at byte {pos} claims {length} bytes, past the end of the file " \
               f"({size} bytes) although the file ends with its footer: a corrupt record length"
        if opcode == OP_CHUNK and pos + 9 + 32 <= size:
            (n,) = struct.unpack_from("<I", mm, pos + 9 + 28)
            if pos + 9 + 32 + n + 8 <= size:
                (data_len,) = struct.unpack_from("<Q", mm, pos + 9 + 32 + n)
                inner = 32 + n + 8 + data_len
                after = pos + 9 + inner
                if after + 9 <= size and mm[after] in _KNOWN_OPCODES:
                    out.faults.append(Fault("length", pos, f"{text}; read by the chunk's own length ({inner} bytes)"))
                    return inner
        out.faults.append(Fault("length", pos, f"{text}; the rest of the data section is unreadable", rest_lost=True))
        return None

    def _scan_chunk(self, out: McapScan, pos: int, avail: int, cut: bool, stamp: StampFn, verify_crc: bool) -> bool:
        mm = self._mm
        body = pos + 9
        header = 8 + 8 + 8 + 4
        if avail < header + 4:
            return False
        uncompressed_size, crc = struct.unpack_from("<QI", mm, body + 16)
        compression, p = _string(mm, body + header)
        if p + 8 > body + avail:
            return False
        (data_len,) = struct.unpack_from("<Q", mm, p)
        data_off = p + 8
        present = min(data_len, body + avail - data_off)
        cut = cut or present < data_len
        chunk = _Chunk(data_off, present, compression, uncompressed_size, cut)
        index = len(self._chunks)
        self._chunks.append(chunk)
        if compression == "":
            with memoryview(mm) as mv, mv[data_off : data_off + present] as data:
                self._checked_walk(out, data, index, stamp, pos, crc if verify_crc and not cut else 0)
        else:
            try:
                data = self._chunk_data(index)
            except SessionError as exc:
                out.faults.append(Fault("crc", pos, f"chunk at byte {pos} cannot be decompressed ({exc})", rest_lost=True))
                return not cut
            self._checked_walk(out, data, index, stamp, pos, crc if verify_crc and not cut else 0)
        return not cut

    def _checked_walk(self, out: McapScan, data, index: int, stamp: StampFn, pos: int, crc: int) -> None:
        """Walk a chunk's records, or, when they fail the chunk's CRC (0: none stored), only count them."""
        actual = crc32(data) if crc else 0
        if actual == crc:
            self._walk_chunk(out, data, index, stamp, pos)
            return
        fault = Fault("crc", pos, f"chunk at byte {pos} fails its CRC (stored 0x{crc:08x}, "
                                  f"computed 0x{actual:08x} over its {len(data)} uncompressed bytes)")
        self._walk_chunk(out, data, index, None, pos, fault)
        out.faults.append(fault)

    def _walk_chunk(self, out: McapScan, data, index: int, stamp: StampFn | None, chunk_pos: int,
                    bad: Fault | None = None) -> None:
        """Register the chunk's records; with ``bad`` given, its messages are only noted as skipped there."""
        pos, end = 0, len(data)
        cut = self._chunks[index].cut
        while pos + 9 <= end:
            opcode, length = struct.unpack_from("<BQ", data, pos)
            if pos + 9 + length > end or (opcode == OP_MESSAGE and length < 22):
                if not cut and bad is None:
                    out.faults.append(Fault(
                        "length", chunk_pos, f"record at byte {pos} of the chunk at byte {chunk_pos} claims {length} "
                        f"bytes, past the chunk's end ({end - pos - 9} left): the rest of the chunk is unreadable",
                        rest_lost=True))
                elif bad is not None:
                    bad.rest_lost = True
                return
            if bad is not None and opcode == OP_MESSAGE:
                channel_id, seq = struct.unpack_from("<HI", data, pos + 9)
                bad.skipped.setdefault(channel_id, []).append(seq)
            else:  # a damaged chunk's schemas and channels are kept: later chunks' messages need them
                self._record(out, opcode, data, pos + 9, length, index, stamp)
            pos += 9 + length

    def _record(self, out: McapScan, opcode: int, buf, pos: int, length: int, chunk: int, stamp: StampFn) -> None:
        if opcode == OP_MESSAGE:
            channel_id, seq, log_time = struct.unpack_from("<HIQ", buf, pos)
            channel = out.channels.get(channel_id)
            if channel is None:
                fault = self._unknown.get(channel_id)
                if fault is None:
                    fault = self._unknown[channel_id] = Fault(
                        "channel", self._file_offset(chunk, pos), f"messages on channel id {channel_id}, which no "
                        f"Channel record defines (first at byte {self._file_offset(chunk, pos)})")
                fault.skipped.setdefault(channel_id, []).append(seq)
                return
            out.sequences.setdefault(channel_id, []).append(seq)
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

    def _file_offset(self, chunk: int, pos: int) -> int:
        """The file offset of byte ``pos`` of a chunk's records (of the chunk record for a compressed one)."""
        if chunk < 0:
            return pos - 9
        c = self._chunks[chunk]
        return c.offset + pos - 9 if c.compression == "" else c.offset

    def verify(self) -> list[Fault]:
        """The whole-file checks beyond the scan's (for ``session info --check``): the data section's
        CRC (DataEnd) and the summary's CRC (Footer), where the writer stored them."""
        faults: list[Fault] = []
        mm, size = self._mm, len(self._mm)
        if not self.ends_properly():
            return [Fault("truncated", size, f"the file does not end with a footer and the closing magic "
                                             f"(cut or unfinished at byte {size})")]
        footer = size - len(MAGIC) - FOOTER_SIZE
        summary_start, summary_offset_start, summary_crc = struct.unpack_from("<QQI", mm, footer + 9)
        if summary_crc:
            start = summary_start or footer
            if start > footer:
                faults.append(Fault("crc", footer, f"footer at byte {footer} points its summary past itself ({start})"))
            else:
                with memoryview(mm) as mv, mv[start:footer + 9 + 16] as covered:
                    actual = crc32(covered)
                if actual != summary_crc:
                    faults.append(Fault("crc", start, f"summary at byte {start} fails its CRC (stored "
                                                      f"0x{summary_crc:08x}, computed 0x{actual:08x})"))
        data_end = self._find_data_end(summary_start or footer)
        if data_end is not None:
            (data_crc,) = struct.unpack_from("<I", mm, data_end + 9)
            if data_crc:
                with memoryview(mm) as mv, mv[:data_end] as covered:
                    actual = crc32(covered)
                if actual != data_crc:
                    faults.append(Fault("crc", data_end, f"data section fails its CRC (DataEnd at byte {data_end}: "
                                                         f"stored 0x{data_crc:08x}, computed 0x{actual:08x})"))
        return faults

    def message_counts(self) -> dict[int, int] | None:
        """Messages per channel id as the summary's Statistics record counts them (None without one)."""
        mm = self._mm
        if not self.ends_properly():
            return None
        footer = len(mm) - len(MAGIC) - FOOTER_SIZE
        (pos,) = struct.unpack_from("<Q", mm, footer + 9)
        while 0 < pos and pos + 9 <= footer:
            opcode, length = struct.unpack_from("<BQ", mm, pos)
            if opcode == OP_STATISTICS and pos + 9 + 46 <= footer:
                (n,) = struct.unpack_from("<I", mm, pos + 9 + 42)
                entries = struct.iter_unpack("<HQ", mm[pos + 9 + 46 : pos + 9 + 46 + n])
                return {cid: count for cid, count in entries}
            pos += 9 + length
        return None

    def _find_data_end(self, limit: int) -> int | None:
        """The offset of the DataEnd record just before ``limit`` (the summary or the footer)."""
        at = limit - (9 + 4)
        if at > 0 and self._mm[at] == OP_DATA_END and struct.unpack_from("<Q", self._mm, at + 1)[0] == 4:
            return at
        return None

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
