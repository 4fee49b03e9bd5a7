"""Rerun logging of a grasp plan: the scene, the hand at the preshape and closed, contacts, the Q trace.

Everything is drawn from the plan dict alone (the plan file, docs/formats.md), so a saved plan can be looked
at later. Entities sit under ``prefix``:

- ``world/object`` and ``world/obstacles/<k>`` (the stand): ellipsoid, cylinder, box or mesh;
- ``hand/preshape`` and ``hand/closed``: ``links`` (capsules of the link radius), ``fingers`` (one
  line strip per finger, base to tip) and ``palm`` (the palm box);
- ``contacts/preshape`` (the 11 contact points Q was computed from, labelled) with
  ``contacts/preshape_normals`` (their palmar normals, 3 cm arrows), and ``contacts/closed`` with
  ``contacts/closed_normals`` (where the closed hand touches the object, the object's normal);
- ``quality/best_q``: the best Q after each iteration on the ``iteration`` timeline.

The scene is logged at the last iteration, so scrubbing the timeline shows the trace growing
beside the final grasp.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from pathlib import Path

import numpy as np

from synergrasp.robot_hand.model import JOINT_NAMES, hand_model

if TYPE_CHECKING:
    from synergrasp.synthesis.plan import GraspPlan

PRESHAPE_COLOR = [120, 160, 255]
CLOSED_COLOR = [255, 150, 60]
CONTACT_COLOR = [255, 60, 60]
OBJECT_COLOR = [200, 200, 200]
NORMAL_LENGTH = 0.03  # m


def _path(prefix: str):
    base = prefix.strip("/")
    return lambda name: f"{base}/{name}" if base else name


def _log_solid(rec, entity: str, solid: dict) -> None:
    """One solid of a plan (its ``to_dict`` form) as the matching rerun archetype."""
    import rerun as rr

    centre = np.asarray(solid["centre"], dtype=float)
    kind = solid["kind"]
    if kind == "sphere":
        rec.log(entity, rr.Ellipsoids3D(half_sizes=[[solid["radius"]] * 3], centers=[centre], colors=[OBJECT_COLOR]))
    elif kind == "cylinder":
        rec.log(entity, rr.Cylinders3D(lengths=[solid["height"]], radii=[solid["radius"]], centers=[centre],
                                       colors=[OBJECT_COLOR]))
    elif kind == "box":
        rec.log(entity, rr.Boxes3D(half_sizes=[np.asarray(solid["size"], float) / 2], centers=[centre], colors=[OBJECT_COLOR]))
    elif kind == "mesh" and Path(solid.get("file", "")).is_file():
        from synergrasp.synthesis.objects import load_mesh

        mesh = load_mesh(solid["file"]).at(centre).mesh
        rec.log(entity, rr.Mesh3D(vertex_positions=np.asarray(mesh.vertices), triangle_indices=np.asarray(mesh.faces),
                                  albedo_factor=OBJECT_COLOR))
    else:  # a mesh whose file is gone: its bounding box
        rec.log(entity, rr.Boxes3D(half_sizes=[np.asarray(solid["extents"], float) / 2], centers=[centre], colors=[OBJECT_COLOR]))


def _log_hand(rec, entity, hand, q: np.ndarray, xyz: np.ndarray, rpy: np.ndarray, color) -> None:
    import rerun as rr
    from scipy.spatial.transform import Rotation

    pose = hand.forward(q, xyz, rpy)
    seg = pose.segments
    d = seg[:, 1] - seg[:, 0]
    lengths = np.linalg.norm(d, axis=-1)
    # Capsules3D run along their local +Z: turn +Z onto each link
    quats = np.array([Rotation.align_vectors([v], [[0.0, 0.0, 1.0]])[0].as_quat() for v in d])
    rec.log(f"{entity}/links", rr.Capsules3D(lengths=lengths, radii=np.full(15, hand.radius), translations=seg[:, 0],
                                             quaternions=quats, colors=[color]))
    rec.log(f"{entity}/fingers", rr.LineStrips3D(list(pose.joints), radii=0.002, colors=[color]))
    R = pose.R
    rec.log(f"{entity}/palm", rr.Boxes3D(half_sizes=[hand.palm_half], centers=[R @ hand.palm_centre + xyz],
                                         quaternions=[Rotation.from_matrix(R).as_quat()], colors=[color]))


def log_plan(rec, plan: GraspPlan, prefix: str = "synthesis") -> None:
    """Log a plan into the open ``rerun.RecordingStream`` ``rec``."""
    import rerun as rr

    path = _path(prefix)
    hand = hand_model()
    trace = list(plan.trace)
    for k, q in enumerate(trace):
        rec.set_time("iteration", sequence=k)
        rec.log(path("quality/best_q"), rr.Scalars(float(q)))
    rec.set_time("iteration", sequence=max(len(trace) - 1, 0))
    _log_solid(rec, path("world/object"), plan.object)
    for k, solid in enumerate(plan.obstacles or []):
        _log_solid(rec, path(f"world/obstacles/{k}"), solid)
    xyz = np.asarray(plan.wrist_world["xyz"], dtype=float)
    rpy = np.asarray(plan.wrist_world["rpy"], dtype=float)
    for stage, color in (("preshape", PRESHAPE_COLOR), ("closed", CLOSED_COLOR)):
        q = np.array([getattr(plan, stage)[n] for n in JOINT_NAMES], dtype=float)
        _log_hand(rec, path(f"hand/{stage}"), hand, q, xyz, rpy, color)
    pre = plan.preshape_contacts
    pts = np.array([c["point"] for c in pre], dtype=float).reshape(-1, 3)
    nrm = np.array([c["normal"] for c in pre], dtype=float).reshape(-1, 3)
    rec.log(path("contacts/preshape"), rr.Points3D(pts, radii=0.003, labels=[c["name"] for c in pre], colors=[PRESHAPE_COLOR]))
    rec.log(path("contacts/preshape_normals"), rr.Arrows3D(origins=pts, vectors=NORMAL_LENGTH * nrm, colors=[PRESHAPE_COLOR]))
    closed = plan.closed_contacts
    cp = np.array([c["point"] for c in closed], dtype=float).reshape(-1, 3)
    cn = np.array([c["normal"] for c in closed], dtype=float).reshape(-1, 3)
    rec.log(path("contacts/closed"), rr.Points3D(cp, radii=0.004, labels=[c["link"] for c in closed], colors=[CONTACT_COLOR]))
    rec.log(path("contacts/closed_normals"), rr.Arrows3D(origins=cp, vectors=NORMAL_LENGTH * cn, colors=[CONTACT_COLOR]))
