"""``synergrasp bench capture``: session read throughput and synthetic-session generation speed.

``read_fps``: 300 frames of 640×480 (rgb8 + 16UC1, the writer's default compression) written with
:class:`~synergrasp.capture.writer.SessionWriter`, then opened and every frame decoded to numpy, the
open (the index scan) included. The content is sensor-like: a smooth shaded scene with fresh per-frame
noise (σ = 3 grey levels) and a depth surface with mm-scale noise and 3 % dropouts, so chunk
compression sees what it would see on a recording, neither constant images nor pure noise.
``compression`` gives the same figures for each chunk compression (read frames/s, write frames/s, MB).
``read_fps`` verifies every chunk's CRC, as every reader does; ``read_fps_without_crc`` reads the same
file with the check off, in the same run and alternating with it, and ``crc_cost`` is the fraction of
read time the check adds (1 − read_fps / read_fps_without_crc).
``generate_fps``: frames/s of one synthetic session by ``synergrasp.datasets.generator``, writing
included; None when the generator is not installed.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

WIDTH, HEIGHT, PERIOD_NS = 640, 480, 33_333_333


def sensor_like_frames(n: int, width: int = WIDTH, height: int = HEIGHT, seed: int = 0):
    """``n`` (colour, depth) pairs: colour (H, W, 3) uint8 RGB, depth (H, W) float32 m with NaN holes."""
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[0:height, 0:width].astype(np.float32)
    scene = np.stack([90 + 60 * np.sin(u / 57.0), 110 + 50 * np.cos(v / 43.0), 120 + 40 * np.sin((u + v) / 71.0)], -1)
    surface = (0.9 + 0.25 * np.sin(u / 150.0) * np.cos(v / 120.0)).astype(np.float32)
    for i in range(n):
        shift = 2 * i
        lit = np.roll(scene, shift, axis=1) * (1.0 + 0.05 * np.sin(i / 15.0))
        color = np.clip(lit + rng.normal(0.0, 3.0, lit.shape), 0, 255).astype(np.uint8)
        depth = np.roll(surface, shift, axis=1) + rng.normal(0.0, 0.002, surface.shape).astype(np.float32)
        depth[rng.random(surface.shape) < 0.03] = np.nan
        yield color, depth


def _write(path: Path, frames, compression: str) -> float:
    from synergrasp.capture.camera import Intrinsics
    from synergrasp.capture.writer import SessionWriter

    k = Intrinsics(WIDTH, HEIGHT, 615.0, 615.0, 319.5, 239.5)
    start = time.perf_counter()
    with SessionWriter(path, k, compression=compression) as writer:
        for i, (color, depth) in enumerate(frames):
            writer.write(i * PERIOD_NS, color, depth)
    return time.perf_counter() - start


def _read(path: Path, verify_crc: bool = True) -> tuple[float, int]:
    from synergrasp.capture.session import SessionReader

    start = time.perf_counter()
    with SessionReader(path, verify_crc=verify_crc) as session:
        count = sum(1 for _ in session.frames())
    return time.perf_counter() - start, count


def read_figures(frames: int, compressions, repeats: int) -> dict:
    """Write ``frames`` sensor-like frames once per compression and time reading them (best of ``repeats``)."""
    data = list(sensor_like_frames(frames))
    out = {}
    with tempfile.TemporaryDirectory(prefix="synergrasp-bench-") as tmp:
        for compression in compressions:
            path = Path(tmp) / f"bench_{compression}.mcap"
            write_s = _write(path, data, compression)
            times = {True: [], False: []}
            _read(path, False)  # untimed: imports and first page touches are neither side's cost
            for _ in range(repeats):
                for verify in (True, False):
                    times[verify].append(_read(path, verify)[0])
            best = min(times[True])
            out[compression] = {
                "read_fps": frames / best,
                "read_fps_without_crc": frames / min(times[False]),
                "write_fps": frames / write_s,
                "mb": path.stat().st_size / 1e6,
            }
            path.unlink()
    return out


def generate_fps() -> float | None:
    """Frames/s of generating one synthetic session (rendering and writing), or None without a generator."""
    try:
        from synergrasp.datasets.generator import SessionSpec, generate_session
    except ImportError:
        return None
    from synergrasp.capture.session import open_session

    spec = SessionSpec(subject=1, object="ball", grasp_type="power", trial=1, seed=7)
    with tempfile.TemporaryDirectory(prefix="synergrasp-bench-") as tmp:
        start = time.perf_counter()
        generated = generate_session(spec, tmp)
        elapsed = time.perf_counter() - start
        with open_session(generated.mcap) as session:
            frames = session.frame_count
    return frames / elapsed


def run(quick: bool = False) -> dict:
    from synergrasp.capture.writer import COMPRESSIONS, DEFAULT_COMPRESSION

    frames = 60 if quick else 300
    compressions = [DEFAULT_COMPRESSION] if quick else [DEFAULT_COMPRESSION] + [
        c for c in COMPRESSIONS if c != DEFAULT_COMPRESSION]
    figures = read_figures(frames, compressions, repeats=1 if quick else 3)
    default = figures[DEFAULT_COMPRESSION]
    return {
        "read_fps": default["read_fps"],
        "read_fps_without_crc": default["read_fps_without_crc"],
        "crc_cost": 1.0 - default["read_fps"] / default["read_fps_without_crc"],
        "generate_fps": generate_fps(),
        "frames": frames,
        "default_compression": DEFAULT_COMPRESSION,
        "compression": figures,
    }
