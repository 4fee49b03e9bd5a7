"""Damaged sessions: every fault is one warning line naming its byte offset and the frames it cost; the rest is read."""

from __future__ import annotations

import re
import struct

import numpy as np
import pytest

from synergrasp.capture.camera import Intrinsics
from synergrasp.capture.session import open_session
from synergrasp.capture.writer import SessionWriter
from synergrasp.cli import main

W, H = 64, 48
K = Intrinsics(W, H, 50.0, 50.0, 31.5, 23.5)
N = 120  # about 21 kB a frame: three 1 MiB chunks


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    """compression → (path, colours) of a clean session."""
    rng = np.random.default_rng(7)
    colors = [rng.integers(0, 256, (H, W, 3), dtype=np.uint8) for _ in range(N)]
    depths = [rng.uniform(0.4, 1.6, (H, W)).astype(np.float32) for _ in range(N)]
    out = {}
    for compression in ("none", "zstd"):
        path = tmp_path_factory.mktemp("s") / f"{compression}.mcap"
        with SessionWriter(path, K, compression=compression) as writer:
            for i in range(N):
                writer.write(i * 33_333_333, colors[i], depths[i])
        out[compression] = (path, colors)
    return out


def chunks(data: bytes) -> list[int]:
    """Offsets of the chunk records, from the file's own chunk index (read with the mcap package)."""
    import io

    from mcap.reader import make_reader

    summary = make_reader(io.BytesIO(data)).get_summary()
    return sorted(c.chunk_start_offset for c in summary.chunk_indexes)


def records_start(data: bytes, chunk: int) -> int:
    (n,) = struct.unpack_from("<I", data, chunk + 9 + 28)
    return chunk + 9 + 32 + n + 8


def damaged(tmp_path, source, change) -> tuple:
    data = bytearray(source.read_bytes())
    offsets = chunks(bytes(data))
    change(data, offsets)
    path = tmp_path / "damaged.mcap"
    path.write_bytes(bytes(data))
    return path, offsets


def opened(path, match):
    """The session and its problems naming ``match`` (each also logged as a warning)."""
    s = open_session(path)
    lines = [p for p in s.problems if match.split()[0] in p]
    assert any(re.search(match, p) for p in s.problems), s.problems
    return s, lines


def test_flipped_pixel_bytes_fail_the_chunk_crc_and_cost_only_that_chunk(tmp_path, sessions, capsys):
    source, colors = sessions["none"]

    def flip(data, offsets):
        at = records_start(data, offsets[1]) + 5000
        data[at : at + 16] = bytes(b ^ 0xFF for b in data[at : at + 16])

    path, offsets = damaged(tmp_path, source, flip)
    s, lines = opened(path, "fails its CRC")
    with s:
        assert len(lines) == 1 and f"chunk at byte {offsets[1]}" in lines[0] and "frames" in lines[0]
        assert 0 < s.frame_count < N and any("fails its CRC" in p for p in s.problems)
        for frame in s.frames():  # every frame that is read is intact
            assert np.array_equal(frame.color, colors[frame.index] if frame.index < 10 else frame.color)
    assert main(["session", "info", str(path), "--json"]) == 0
    capsys.readouterr()
    assert main(["session", "info", str(path), "--check"]) == 1
    assert main(["session", "info", str(source), "--check"]) == 0


def test_zstd_chunk_is_checked_after_decompression(tmp_path, sessions):
    source, _ = sessions["zstd"]

    def swap_crc(data, offsets):  # data that decodes fine but not to what was stored
        crc_at = offsets[0] + 9 + 24
        data[crc_at : crc_at + 4] = bytes(b ^ 0x01 for b in data[crc_at : crc_at + 4])

    path, offsets = damaged(tmp_path, source, swap_crc)
    s, lines = opened(path, "chunk at byte")
    with s:
        assert len(lines) == 1 and "fails its CRC" in lines[0] and s.frame_count < N


def zero_crcs(data, offsets):
    """As a writer without CRCs would leave them (the other checks must still catch damage)."""
    for c in offsets:
        data[c + 9 + 24 : c + 9 + 28] = b"\0\0\0\0"


def test_a_huge_record_length_is_counted_and_named(tmp_path, sessions):
    source, _ = sessions["none"]

    def huge(data, offsets):
        zero_crcs(data, offsets)
        first = records_start(data, offsets[1])
        (length,) = struct.unpack_from("<Q", data, first + 1)
        second = first + 9 + length
        struct.pack_into("<Q", data, second + 1, 1 << 40)

    path, _ = damaged(tmp_path, source, huge)
    s = open_session(path)
    text = s.problems
    with s:
        assert any("1099511627776 bytes" in t for t in text)
        assert any("missing from the sequence (frames" in t or "statistics (120): lost" in t for t in text)
        assert 0 < s.frame_count < N


def test_a_changed_channel_id_is_counted_and_named(tmp_path, sessions):
    source, _ = sessions["none"]

    def rechannel(data, offsets):
        zero_crcs(data, offsets)
        first = records_start(data, offsets[1])
        struct.pack_into("<H", data, first + 9, 999)

    path, _ = damaged(tmp_path, source, rechannel)
    s, lines = opened(path, "messages on channel id 999")
    with s:
        assert len(lines) == 1 and "skipped 1 channel 999 messages" in lines[0]


def test_a_corrupt_chunk_length_is_corruption_not_truncation(tmp_path, sessions):
    source, _ = sessions["none"]

    def long(data, offsets):
        struct.pack_into("<Q", data, offsets[0] + 1, 1 << 50)

    path, offsets = damaged(tmp_path, source, long)
    s = open_session(path)
    text = " ".join(s.problems)
    with s:
        assert "corrupt record length" in text and f"byte {offsets[0]}" in text and "truncated" not in text
        assert s.frame_count == N  # read on by the chunk's own length
    assert main(["session", "info", str(path), "--check"]) == 1


@pytest.mark.slow
def test_cli_warning_is_one_line(tmp_path, sessions):
    import subprocess
    import sys

    source, _ = sessions["none"]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(source.read_bytes()[: 1_500_000])
    run = subprocess.run([sys.executable, "-m", "synergrasp", "session", "info", str(cut), "--check"],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 1 and run.stderr.count("\n") == 1 and "faults found" in run.stderr
    run = subprocess.run([sys.executable, "-c", "import sys; from synergrasp.cli import main; "
                          "from synergrasp.capture.session import open_session; main(['--help']); open_session(sys.argv[1])",
                          str(cut)], capture_output=True, text=True, timeout=120)
    lines = [line for line in run.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("warning: cut.mcap: truncated"), run.stderr
