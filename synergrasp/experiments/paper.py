"""Running the cases and checking the claims: the results of ``synergrasp experiments paper``."""

from __future__ import annotations

import time
from dataclasses import asdict
from typing import Callable, Iterable

from synergrasp.experiments.cases import CASES, Runner
from synergrasp.experiments.claims import claims, halves
from synergrasp.experiments.settings import FORMAT, ExperimentSettings


def run_paper(settings: ExperimentSettings | None = None, synergies=None, cases: tuple[str, ...] | None = None,
              iterate: Callable[[list], Iterable] | None = None) -> dict:
    """Run the cases (all, or the named ones) and, when all ran, check the claims; the results dict.

    Each claim carries its verdicts on each half of the seeds (``halves``) and ``stable``: no two of
    the three verdicts (all seeds, each half) say holds and fails.

    ``iterate`` wraps the list of cases, e.g. in a progress bar.
    """
    s = settings or ExperimentSettings()
    runner = Runner(synergies, s.bounds)
    runner.warm_up()
    chosen = [c for c in CASES if cases is None or c[0] in cases]
    results = {"format": FORMAT, "settings": asdict(s), "synergies_source": runner.synergies.source,
               "cases": {}, "timings": {}}
    for key, _, fn in (iterate or list)(chosen):
        t0 = time.perf_counter()
        results["cases"][key] = fn(s, runner)
        results["timings"][f"{key}_s"] = time.perf_counter() - t0
    if cases is None:
        results["claims"] = claims(results, s)
        split = halves(results, s)
        for c in results["claims"]:
            c["halves"] = split[c["id"]]
            c["stable"] = not {"holds", "fails"} <= {c["verdict"], *split[c["id"]].values()}
    return results


def deterministic_view(obj):
    """``obj`` without its timings (keys ending in ``_ms`` or ``_s``): what a seed fixes."""
    if isinstance(obj, dict):
        return {k: deterministic_view(v) for k, v in obj.items()
                if not (k.endswith("_ms") or (k.endswith("_s") and k != "reach_duration_s") or k == "timings")}
    if isinstance(obj, list):
        return [deterministic_view(v) for v in obj]
    return obj
