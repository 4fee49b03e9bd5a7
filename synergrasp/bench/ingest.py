"""``synergrasp bench ingest``: sessions/min through the real ingest (decode → detect → track →
extract → commit) with 1 and 2 worker processes, on generated sessions; and, when the reference
data is present, the West–Hogan variance-accounted-for check (per-subject mean-centred PCA of
``X_R2G_bySubject.mat`` against the authors' ``VAF_R2G_bySubject.mat``)."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

REFERENCE = Path(__file__).resolve().parents[2].parent / "shared" / "reference"


def _sessions(out_dir: Path, count: int) -> list[Path]:
    from synergrasp.datasets.generator import SessionSpec, generate_session

    objects, grasps = ["ball", "cylinder"], ["power", "tridigital"]
    specs = [
        SessionSpec(subject=1 + i % 3, object=objects[i % 2], grasp_type=grasps[(i // 2) % 2], trial=1 + i, seed=100 + i)
        for i in range(count)
    ]
    return [generate_session(spec, out_dir).mcap for spec in specs]


def _rate(paths: list[Path], db: Path, workers: int) -> tuple[float, int]:
    from synergrasp.database.ingest import IngestSettings, ingest

    start = time.perf_counter()
    report = ingest(paths, db, settings=IngestSettings(workers=workers))
    elapsed = time.perf_counter() - start
    return 60.0 * report.count("done") / elapsed, report.count("failed")


def west_hogan_vaf(folder: Path) -> dict:
    """Per subject: our PC1, PC2, PC1+PC2 and the authors' PC1+PC2, and the largest difference."""
    from synergrasp.database.matfile import load_mat, only_variable
    from synergrasp.database.pca import variance_accounted_for

    x = only_variable(folder, load_mat(folder / "X_R2G_bySubject.mat"))
    theirs = only_variable(folder, load_mat(folder / "VAF_R2G_bySubject.mat"))[:2].sum(axis=0)
    ours = variance_accounted_for(x)
    table = {
        f"subject_{s + 1}": {"pc1": round(float(ours[s, 0]), 4), "pc2": round(float(ours[s, 1]), 4),
                             "pc1_pc2": round(float(ours[s, :2].sum()), 4), "authors_pc1_pc2": round(float(theirs[s]), 4)}
        for s in range(x.shape[2])
    }
    return {"max_abs_diff": float(np.max(np.abs(ours[:, :2].sum(axis=1) - theirs))), "per_subject": table}


def run(quick: bool = False) -> dict:
    count = 4 if quick else 8
    with tempfile.TemporaryDirectory(prefix="synergrasp-bench-ingest-") as tmp:
        folder = Path(tmp)
        paths = _sessions(folder, count)
        one, failed_one = _rate(paths, folder / "one.sqlite", 1)
        two, failed_two = _rate(paths, folder / "two.sqlite", 2)
    figures = {
        "sessions_per_min_1_worker": one,
        "sessions_per_min_2_workers": two,
        "sessions": count,
        "failed": failed_one + failed_two,
        "speedup_2_workers": two / one if one else float("nan"),
    }
    wh = REFERENCE / "handdata" / "west_hogan_cyberglove"
    if (wh / "X_R2G_bySubject.mat").is_file():
        figures["west_hogan_vaf"] = west_hogan_vaf(wh)
    return figures
