"""Where a hidden finger cannot be: the depth image shows the camera seeing past it.

A long finger whose PIP, DIP and tip markers are unseen is somewhere the camera cannot see it:
behind the object, its neighbours or the palm. Where the depth image has a surface well behind a
predicted marker's pixels, the camera would have seen the marker there (:func:`seen_past`), so the
finger is elsewhere; :func:`out_of_sight_flexion` finds how much further it must flex to vanish.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from synergrasp.capture.camera import Intrinsics
from synergrasp.estimation.finger_refit import FINGER_JOINTS, LONG_MARKERS
from synergrasp.estimation.handmodel import JOINT_LIMITS, JOINT_STATES


class View(NamedTuple):
    """What the tests need: markers_of (pose states (K, 23) → markers (K, 21, 3) m, camera frame),
    the camera, the depth patch's half-size (px), the band behind a marker that counts as seen
    past (m), how many of a finger's hidden markers the camera must see past, and the flexion
    search step (rad)."""

    markers_of: Callable[[np.ndarray], np.ndarray]
    intrinsics: Intrinsics
    patch_px: int
    band_m: float
    markers: int
    flex_step: float


@functools.cache
def _patch_offsets(r: int) -> np.ndarray:
    """(n², 2) pixel offsets of the square patch of half-size r."""
    g = np.arange(-r, r + 1)
    return np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)


def seen_past(view: View, states: np.ndarray, f: int, depth: np.ndarray) -> np.ndarray:
    """(K,) for pose states (K, 23): whether at least ``view.markers`` of long finger f's PIP, DIP
    and tip markers have, over their whole depth patch, a surface more than ``view.band_m`` behind
    them (the camera would see them there). depth: (H, W) m, NaN invalid."""
    markers = view.markers_of(states)[:, LONG_MARKERS[f, 1:]]  # (K, 3, 3): PIP, DIP, tip
    uv = np.rint(view.intrinsics.project(markers.reshape(-1, 3))).astype(int).reshape(len(states), 3, 1, 2)
    h, w = depth.shape
    # the whole patch around the pixel, so that a prediction a few pixels off the finger's
    # silhouette does not count as seeing past it
    pix = uv + _patch_offsets(view.patch_px)
    inside = ((pix[..., 0] >= 0) & (pix[..., 0] < w) & (pix[..., 1] >= 0) & (pix[..., 1] < h)).all(axis=2)
    d = depth[np.clip(pix[..., 1], 0, h - 1), np.clip(pix[..., 0], 0, w - 1)]
    with np.errstate(invalid="ignore"):
        behind = (d > markers[..., 2:3] + view.band_m).all(axis=2)  # NaN: not behind
    return (inside & behind).sum(axis=1) >= view.markers


def out_of_sight_flexion(view: View, x: np.ndarray, f: int, depth: np.ndarray | None) -> tuple[float, float] | None:
    """(MCP, PIP) flexion (rad) at which long finger f (0 = index) of pose state x (23,), whose PIP,
    DIP and tip markers are unseen, would be out of sight, or None when it already is where the
    state has it (or there is no depth image).

    Out of sight: not :func:`seen_past`. The finger is flexed further (MCP and PIP together, in
    ``view.flex_step`` steps, to their limits) until it is; a finger seen from the side vanishes
    behind the object or its neighbours, and what flexion that takes is what the depth image
    says, not a fixed curl.
    """
    if depth is None:
        return None
    mcp, pip = FINGER_JOINTS[f, 0], FINGER_JOINTS[f, 2]
    if not seen_past(view, x[None], f, depth)[0]:  # the usual case: nothing to search
        return None
    limits = JOINT_LIMITS[:, 1]
    room = min(limits[mcp - JOINT_STATES.start] - x[mcp], limits[pip - JOINT_STATES.start] - x[pip])
    steps = np.arange(view.flex_step, max(room, 0.0) + 1e-9, view.flex_step)
    if not len(steps):
        return None
    states = np.tile(x, (len(steps), 1))
    states[:, mcp] += steps
    states[:, pip] += steps
    hid = np.flatnonzero(~seen_past(view, states, f, depth))
    k = int(hid[0]) if len(hid) else len(steps) - 1
    return float(states[k, mcp]), float(states[k, pip])
