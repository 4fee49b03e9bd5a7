"""dex-retargeting (AnyTeleop's DexPilot optimizer) on the DLR/HIT Hand II, as ``bench retarget``'s peer.

An optional benchmark dependency (the ``peers`` extra: dex-retargeting, with pinocchio and nlopt
from its own requirements and torch, which it imports; install torch's CPU wheel first). Its public
API only: a :class:`dex_retargeting.retargeting_config.RetargetingConfig` of type ``dexpilot`` on
the hand's URDF (robot/hand_urdf.py, written to a temporary folder), wrist link ``hand`` (the hand
frame), fingertip links ``{finger}_tip`` thumb first, the 15 actuated joints as its target joints
(the distal joints are the URDF's mimic joints, which it follows through its mimic adaptor),
scaling 1 and no low-pass filter; ``SeqRetargeting.retarget(ref_value)``.

The targets are ours: the fingertip targets (N, 5, 3) the bench scores both solvers against
(database/retarget.py's :func:`human_targets`, already scaled onto the robot's fingers, in the hand
frame), turned into DexPilot's vectors (its fingertip pairs, then wrist → fingertip, in the order its
optimizer names them). DexPilot applies its own pinch projection to pairs closer than its
``project_dist`` (3 cm). It knows nothing of self-collision. Each posture starts from the same warm
start as ours (the joint mapping), set with ``set_qpos``.
"""

from __future__ import annotations

import importlib.util
import tempfile
import time
from pathlib import Path

import numpy as np

from synergrasp.hardware import HAND_FINGERS, HAND_JOINT_NAMES

NAME = "dex-retargeting"


def installed() -> bool:
    """Whether dex-retargeting (and torch, which it imports) can be imported."""
    return all(importlib.util.find_spec(m) is not None for m in ("dex_retargeting", "torch", "pinocchio", "nlopt"))


class DexPilotPeer:
    """dex-retargeting's DexPilot retargeting of the hand, built once (a URDF in a temporary folder)."""

    def __init__(self) -> None:
        import torch
        from dex_retargeting.retargeting_config import RetargetingConfig

        from synergrasp.robot.hand_urdf import ROOT_LINK, tip_link, write_hand_urdf

        torch.set_num_threads(1)   # one core, as ours
        self._folder = tempfile.TemporaryDirectory(prefix="synergrasp-dex-")
        urdf = write_hand_urdf(Path(self._folder.name) / "dlr_hit_hand_ii.urdf")
        config = RetargetingConfig(type="dexpilot", urdf_path=str(urdf), wrist_link_name=ROOT_LINK,
                                   finger_tip_link_names=[tip_link(f) for f in HAND_FINGERS],
                                   target_joint_names=list(HAND_JOINT_NAMES), scaling_factor=1.0, low_pass_alpha=-1.0)
        self.retargeting = config.build()
        optimizer = self.retargeting.optimizer
        links = [ROOT_LINK] + [tip_link(f) for f in HAND_FINGERS]
        self._origin = np.array([links.index(n) for n in optimizer.origin_link_names])
        self._task = np.array([links.index(n) for n in optimizer.task_link_names])
        names = list(self.retargeting.joint_names)   # pinocchio's order, distal joints included
        self._ours = np.array([names.index(n) for n in HAND_JOINT_NAMES])
        self._dof = len(names)
        self.version = _version()

    def reference(self, tips: np.ndarray) -> np.ndarray:
        """DexPilot's reference vectors (N, V, 3) from fingertip targets (N, 5, 3) in the hand frame (m)."""
        points = np.concatenate([np.zeros(tips.shape[:-2] + (1, 3)), tips], axis=-2)   # the wrist link at the origin
        return points[..., self._task, :] - points[..., self._origin, :]

    def retarget(self, tips: np.ndarray, starts: np.ndarray) -> tuple[np.ndarray, list[float], list[float]]:
        """Robot postures (N, 15) rad for fingertip targets (N, 5, 3), each from its start (N, 15); and each
        posture's wall and CPU (this thread's) time (ms)."""
        ref = self.reference(np.asarray(tips, dtype=float))
        out = np.empty((len(ref), 15))
        wall, cpu = [], []
        full = np.zeros(self._dof)
        for n, (vectors, start) in enumerate(zip(ref, np.asarray(starts, dtype=float))):
            full[self._ours] = start
            self.retargeting.set_qpos(full.copy())
            t0, c0 = time.perf_counter(), time.thread_time()
            q = self.retargeting.retarget(vectors)
            wall.append(1e3 * (time.perf_counter() - t0))
            cpu.append(1e3 * (time.thread_time() - c0))
            out[n] = np.asarray(q, dtype=float)[self._ours]
        return out, wall, cpu


def _version() -> str:
    from importlib.metadata import version

    return version("dex-retargeting")
