"""``synergrasp synthesize``: a grasp plan for an object from synergies (eigengrasp + wrist annealing)."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import typer

from synergrasp.cli.app import app
from synergrasp.cli.common import console, emit_json, err_console, key_value_table
from synergrasp.errors import SynthesisError

MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off")


def _numbers(text: str | None, n: int, flag: str) -> list[float] | None:
    if text is None:
        return None
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise SynthesisError(f"{flag} needs {n} comma-separated numbers, got {text!r}") from None
    if len(values) != n or not all(math.isfinite(v) for v in values):
        raise SynthesisError(f"{flag} needs {n} comma-separated finite numbers, got {text!r}")
    return values


def load_scene(name: str, at: list[float] | None):
    """A catalogue object by name, or a mesh file (metres)."""
    from synergrasp.synthesis.objects import catalogue_scene, mesh_scene

    if Path(name).suffix.lower() in MESH_SUFFIXES:
        return mesh_scene(name, at)
    return catalogue_scene(name, at)


@app.command("synthesize")
def synthesize(
    object_: str = typer.Option(..., "--object", help="A catalogue object (ball, cylinder, box, ...) or a mesh file (.stl/.obj, metres)."),
    out: Path = typer.Option(..., "-o", "--out", help="The plan JSON to write."),
    synergies: Path | None = typer.Option(None, "--synergies", help="Synergies JSON (default: the package's set for this hand)."),
    at: str | None = typer.Option(None, "--at", help="Object centre x,y,z in the world (m)."),
    iterations: int = typer.Option(1000, "--iterations", min=1, help="Annealing iterations (candidates evaluated)."),
    seed: int = typer.Option(0, "--seed"),
    bounds: str = typer.Option("paper", "--bounds", help="paper (Table I) or wide (Case 2 orientations)."),
    temperature: str = typer.Option("eq5", "--temperature", help="Start temperature: eq5, 100 or vector."),
    fixed_wrist: str | None = typer.Option(None, "--fixed-wrist", help="x,y,z,roll,pitch,yaw (m, rad): search only the amplitudes."),
    start_rpy: str | None = typer.Option(None, "--start-rpy", help="Start wrist roll,pitch,yaw (rad; default: the synergies' Table II values)."),
    chains: int = typer.Option(0, "--chains", min=0, help="Run this many chains batched with numpy (0: one compiled chain)."),
    rrd: Path | None = typer.Option(None, "--rrd", help="Write a rerun recording of the grasp and the Q trace."),
    json_out: bool = typer.Option(False, "--json", help="Print one JSON object (the plan's summary)."),
) -> None:
    """Synthesise a grasp: annealing over two eigengrasp amplitudes and the wrist pose, then close the fingers."""
    from synergrasp.synthesis.plan import save_plan
    from synergrasp.synthesis.planner import PlannerSettings, load_synergies, plan

    scene = load_scene(object_, _numbers(at, 3, "--at"))
    syn = load_synergies(synergies)
    settings = PlannerSettings(iterations=iterations, seed=seed, bounds=bounds, temperature=temperature,
                               fixed_wrist=_numbers(fixed_wrist, 6, "--fixed-wrist"), chains=chains,
                               wrist_rpy_start=_numbers(start_rpy, 3, "--start-rpy"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = plan(scene, syn, settings)
    for note in result["warnings"]:
        err_console.print(f"warning: {note}", style="yellow")
    save_plan(out, result)
    if rrd is not None:
        record(rrd, scene, result)
    summary = {
        "plan": str(out),
        "object": result["object"]["name"],
        "quality": result["quality"],
        "collision_free": result["collision_free"],
        "contacts": result["contacts"],
        "epsilon": result["epsilon"],
        "grasp_type": result["grasp_type"],
        "wrist_world": result["wrist_world"],
        "timings": result["timings"],
    }
    if json_out:
        emit_json(summary)
        return
    w = result["wrist_world"]
    rows = {
        "object": f"{summary['object']} ({result['object']['kind']}) at {[round(v, 3) for v in result['object']['centre']]} m",
        "Q (eq. 2)": f"{result['quality']:.3f}  (α = {result['alpha']} m, {iterations} iterations)",
        "collision-free": result["collision_free"],
        "closed contacts": f"{result['contacts']}: {', '.join(c['link'] for c in result['closed_contacts']) or '-'}",
        "epsilon": f"{result['epsilon']:.4f}",
        "grasp type": result["grasp_type"],
        "amplitudes": ", ".join(f"{a:.3f}" for a in result["amplitudes"]),
        "wrist xyz (m)": ", ".join(f"{v:.3f}" for v in w["xyz"]),
        "wrist rpy (deg)": ", ".join(f"{math.degrees(v):.1f}" for v in w["rpy"]),
        "time (ms)": ", ".join(f"{k.removesuffix('_ms')} {v:.1f}" for k, v in result["timings"].items() if "cpu" not in k),
        "plan": str(out),
    }
    console.print(key_value_table("synthesize", rows))


def record(path: Path, scene, result: dict) -> None:
    """A rerun recording: the object, the hand at the preshape and closed, contacts with normals, the Q trace."""
    import numpy as np
    import rerun as rr
    from scipy.spatial.transform import Rotation

    from synergrasp.synthesis.hand import JOINT_NAMES, load_hand
    from synergrasp.viz import recording

    hand = load_hand()
    xyz = np.asarray(result["wrist_world"]["xyz"])
    rpy = np.asarray(result["wrist_world"]["rpy"])
    with recording(path, "synergrasp-synthesize") as rec:
        for i, q in enumerate(result["trace"]):
            rec.set_time("iteration", sequence=i)
            rec.log("quality/best_q", rr.Scalars(q))
        rec.set_time("iteration", sequence=len(result["trace"]))
        _log_solid(rec, "world/object", scene.target, rr)
        for k, s in enumerate(scene.obstacles):
            _log_solid(rec, f"world/obstacle_{k}", s, rr)
        for stage in ("preshape", "closed"):
            q = np.array([result[stage][n] for n in JOINT_NAMES])
            pose = hand.forward(q, xyz, rpy)
            seg = pose.segments
            d = seg[:, 1] - seg[:, 0]
            lengths = np.linalg.norm(d, axis=-1)
            rot, _ = zip(*[Rotation.align_vectors([v], [[0, 0, 1.0]]) for v in d])
            quats = np.array([r.as_quat() for r in rot])
            rec.log(f"world/hand_{stage}/links", rr.Capsules3D(lengths=lengths, radii=np.full(15, hand.radius),
                                                              translations=seg[:, 0], quaternions=quats))
            R = pose.R
            rec.log(f"world/hand_{stage}/palm", rr.Boxes3D(half_sizes=[hand.palm_half], centers=[R @ hand.palm_centre + xyz],
                                                           quaternions=[Rotation.from_matrix(R).as_quat()]))
        pts = np.array([c["point"] for c in result["preshape_contacts"]])
        nrm = np.array([c["normal"] for c in result["preshape_contacts"]])
        rec.log("world/preshape_contacts", rr.Points3D(pts, radii=0.003, labels=[c["name"] for c in result["preshape_contacts"]]))
        rec.log("world/preshape_normals", rr.Arrows3D(origins=pts, vectors=0.03 * nrm))
        if result["closed_contacts"]:
            cp = np.array([c["point"] for c in result["closed_contacts"]])
            cn = np.array([c["normal"] for c in result["closed_contacts"]])
            rec.log("world/closed_contacts", rr.Points3D(cp, radii=0.004, colors=[255, 60, 60]))
            rec.log("world/closed_normals", rr.Arrows3D(origins=cp, vectors=0.03 * cn, colors=[255, 60, 60]))


def _log_solid(rec, entity: str, solid, rr) -> None:
    import numpy as np

    if solid.kind == "sphere":
        rec.log(entity, rr.Ellipsoids3D(radii=[solid.radius_m], centers=[solid.centre]))
    elif solid.kind == "cylinder":
        rec.log(entity, rr.Cylinders3D(lengths=[solid.height], radii=[solid.radius_m], centers=[solid.centre]))
    elif solid.kind == "box":
        rec.log(entity, rr.Boxes3D(half_sizes=[solid.size / 2], centers=[solid.centre]))
    else:
        m = solid.mesh
        rec.log(entity, rr.Mesh3D(vertex_positions=np.asarray(m.vertices), triangle_indices=np.asarray(m.faces)))
