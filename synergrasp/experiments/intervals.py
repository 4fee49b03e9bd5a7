"""95 % intervals over seeds and the verdict they give against a claim's threshold.

A claim's statistic is measured over random seeds; one point estimate flips with the sample, so
each verdict reads where the statistic's 95 % interval lies against the claim's threshold:
``holds`` when the whole interval is on the claim's side, ``fails`` when it is wholly on the other
side, ``undecided`` when it straddles the threshold (more seeds would decide it). Proportions get
Wilson's score interval; other statistics (a difference of medians, a rank correlation) a
percentile bootstrap over seeds with a fixed generator, so a seed's results fix the interval too
(and only from ``MIN_BOOTSTRAP`` seeds on: below that a verdict is undecided).
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

LEVEL = 0.95
RESAMPLES = 2000
#: A percentile bootstrap over fewer seeds than this is too narrow to carry a verdict (its interval
#: then reads (nan, nan): undecided); Wilson's interval is sound at any n.
MIN_BOOTSTRAP = 8
VERDICTS = ("holds", "fails", "undecided", "not testable")


def wilson(k: int, n: int, level: float = LEVEL) -> tuple[float, float]:
    """Wilson score interval (lo, hi) of the proportion k / n; (0, 1) when n = 0."""
    from scipy.stats import binomtest

    if n == 0:
        return 0.0, 1.0
    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=level, method="wilson")
    return float(ci.low), float(ci.high)


def bootstrap(samples: Sequence[Sequence[float]], statistic: Callable[..., float], level: float = LEVEL,
              paired: bool = False, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval (lo, hi) of ``statistic(*samples)``.

    ``samples``: one 1-D sequence per group (seeds); independent groups are resampled each on its
    own, ``paired`` groups (the same seeds, equal lengths) by one common draw of seed indices.
    Resamples whose statistic is not finite are dropped; (nan, nan) if none is left, or if a group
    has fewer than ``MIN_BOOTSTRAP`` values.
    """
    from scipy.stats import bootstrap as scipy_bootstrap

    data = tuple(np.asarray(s, dtype=float) for s in samples)
    if any(d.size < MIN_BOOTSTRAP for d in data):
        return float("nan"), float("nan")
    res = scipy_bootstrap(data, statistic, n_resamples=RESAMPLES, confidence_level=level, method="percentile",
                          paired=paired, vectorized=False, rng=np.random.default_rng(seed))
    dist = np.asarray(res.bootstrap_distribution, dtype=float)
    dist = dist[np.isfinite(dist)]
    if dist.size == 0:
        return float("nan"), float("nan")
    tail = (1.0 - level) / 2.0
    lo, hi = np.quantile(dist, [tail, 1.0 - tail])
    return float(lo), float(hi)


def verdict(interval: tuple[float, float], threshold: float, holds_below: bool) -> str:
    """``holds`` / ``fails`` / ``undecided``: where ``interval`` lies against ``threshold``.

    ``holds_below``: the claim holds for values below the threshold (else above); a value on the
    threshold itself is not the claim's side.
    """
    lo, hi = interval
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return "undecided"
    if holds_below:
        return "holds" if hi < threshold else "fails" if lo >= threshold else "undecided"
    return "holds" if lo > threshold else "fails" if hi <= threshold else "undecided"


def combine(verdicts: Sequence[str]) -> str:
    """One claim over several objects (or comparisons), each of which must hold: ``fails`` if any
    fails, ``holds`` if all hold, ``not testable`` if none could be tested, else ``undecided``."""
    known = [v for v in verdicts if v != "not testable"]
    if not known:
        return "not testable"
    if "fails" in known:
        return "fails"
    if len(known) == len(verdicts) and all(v == "holds" for v in known):
        return "holds"
    return "undecided"
