"""``synergrasp synthesize``: a grasp plan for an object from synergies (eigengrasp + wrist annealing)."""

from __future__ import annotations

import math
import sys
from contextlib import nullcontext
from pathlib import Path

import typer

from synergrasp.cli.app import app
from synergrasp.cli.common import console, emit_json, err_console, key_value_table
from synergrasp.errors import SynthesisError

def _choice(sel: dict) -> str:
    held = {"palm": "holds: a palm grasp (object over the palm, fingers wrapping it)",
            "force closure": "holds: ≥ 3 contacts, thumb opposing, ε > 0",
            "hold": "holds: its hold margin reaches the object's weight"}.get(sel["kind"], "none held: the best kept")
    return (f"state {sel['rank'] + 1} of {sel['kept']} kept by Q (best Q {sel['best_q']:.3f}) of the chain with seed "
            f"{sel['chain_seed']} ({sel['chains']} annealed), {sel['closings']} closed; {held}"
            + (f" (hold margin {sel['margin']:.2f} object weights)" if "margin" in sel else ""))


def _verified(verification) -> str:
    from synergrasp.robot.verify import describe

    return describe(verification)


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


def check_request(scene, settings) -> None:
    """Refuse what no search can satisfy, before searching: an object beyond the arm's reach, a fixed
    wrist beyond the arm's reach or outside the bounds' position box (where no hand can touch it)."""
    import numpy as np

    from synergrasp.robot.arm import load_arm
    from synergrasp.robot_hand.model import hand_model
    from synergrasp.synthesis.bounds import table_one
    from synergrasp.synthesis.variables import WRIST_XYZ

    arm, hand = load_arm(), hand_model()
    shoulder = np.asarray(settings.robot_base_world["xyz"], float) + [0.0, 0.0, arm.shoulder_height]
    reach = arm.reach + arm.flange_offset + hand.l_hand
    centre = np.asarray(scene.target.centre, float)
    far = float(np.linalg.norm(centre - shoulder))
    if far > reach:
        raise SynthesisError(f"the object at {np.round(centre, 3).tolist()} m is {far:.2f} m from the arm's shoulder, "
                             f"beyond its reach of {reach:.2f} m (arm {arm.reach:.2f} + flange {arm.flange_offset:.3f} "
                             f"+ hand {hand.l_hand:.3f} m)")
    if settings.fixed_wrist is None:
        return
    wrist = np.asarray(settings.fixed_wrist[:3], float)
    if np.linalg.norm(wrist - shoulder) > arm.reach + arm.flange_offset:
        raise SynthesisError(f"--fixed-wrist at {wrist.tolist()} m is beyond the arm's reach "
                             f"({arm.reach + arm.flange_offset:.2f} m from its shoulder)")
    box = table_one(scene.target, hand.l_hand, hand.h_hand, np.array([[-2.0, 2.0]] * 2), settings.bounds)
    for name, value, lo, hi in zip(("x", "y", "z"), wrist, box.lower[WRIST_XYZ], box.upper[WRIST_XYZ]):
        if not lo - 1e-9 <= value <= hi + 1e-9:
            raise SynthesisError(f"--fixed-wrist {name} = {value:g} m lies outside the bounds' {name} interval "
                                 f"[{lo:.3f}, {hi:.3f}] m for this object: the hand could not reach it from there")


@app.command("synthesize")
def synthesize(
    object_: str = typer.Option(..., "--object", help="A catalogue object (ball, cylinder, box, ...) or a mesh file (.stl/.obj, metres)."),
    out: Path = typer.Option(..., "-o", "--out", help="The plan JSON to write."),
    synergies: Path | None = typer.Option(None, "--synergies", help="Synergies JSON (default: the package's set for this hand)."),
    at: str | None = typer.Option(None, "--at", help="Object centre x,y,z in the world (m)."),
    iterations: int = typer.Option(1000, "--iterations", min=1, help="Annealing iterations (candidates evaluated)."),
    seed: int = typer.Option(0, "--seed"),
    bounds: str = typer.Option("reconstructed", "--bounds", help="reconstructed (the reading the figures were measured on), "
                              "paper (Table I literally) or wide (Case 2 orientations); see synthesis/bounds.py."),
    distance: str | None = typer.Option(None, "--distance", help="Case 1: hand–object distance along the reaching direction (m): "
                                        "the palm's leading edge this far short of the object's near surface "
                                        "(default, or 'none': Table I's whole x interval)."),
    temperature: str = typer.Option("eq5", "--temperature", help="Start temperature: eq5, 100 or vector."),
    fixed_wrist: str | None = typer.Option(None, "--fixed-wrist", help="x,y,z,roll,pitch,yaw (m, rad): search only the amplitudes."),
    start_rpy: str | None = typer.Option(None, "--start-rpy", help="Start wrist roll,pitch,yaw (rad; default: the synergies' Table II values)."),
    chains: int = typer.Option(0, "--chains", min=0, help="Run this many chains batched with numpy (0: one compiled chain)."),
    verify: bool = typer.Option(False, "--verify", help="Execute candidate plans in MuJoCo (reach's end onwards, parallel "
                                "rollouts) and keep the first that holds the object in every run (lifted, then the "
                                "disturbance test), as planned and with the wrist displaced."),
    verify_runs: int = typer.Option(4, "--verify-runs", min=1, help="Simulated runs per candidate with --verify."),
    density: float = typer.Option(300.0, "--density", help="The object's density (kg/m³, > 0) for its simulated mass "
                                  "(volume × density); stored in the plan. Default: a hollow plastic or light wooden object."),
    rank: str = typer.Option("rules", "--rank", help="The final choice's order: rules (a palm grasp, else force "
                             "closure) or hold (the hold margin: contact forces within the joint torques and friction "
                             "against gravity and the disturbance test's pushes, synthesis/hold.py)."),
    rrd: Path | None = typer.Option(None, "--rrd", help="Write a rerun recording of the grasp and the Q trace."),
    json_out: bool = typer.Option(False, "--json", help="Print one JSON object (the plan's summary)."),
) -> None:
    """Synthesise a grasp: annealing over two eigengrasp amplitudes and the wrist pose, then close the fingers.

    The plan is written after its --rrd: it is the unit, and the pair is complete when it exists."""
    from synergrasp.synthesis.objects import load_scene
    from synergrasp.synthesis.plan import check_density, save_plan
    from synergrasp.synthesis.planner import PlannerSettings, load_synergies, plan

    density = check_density(density, "--density")
    scene = load_scene(object_, _numbers(at, 3, "--at"))
    syn = load_synergies(synergies)
    distance_m = PlannerSettings.distance_m if distance is None else (None if distance.lower() == "none" else _numbers(distance, 1, "--distance")[0])
    settings = PlannerSettings.flat(iterations=iterations, seed=seed, bounds=bounds, temperature=temperature, distance_m=distance_m,
                                    fixed_wrist=_numbers(fixed_wrist, 6, "--fixed-wrist"), chains=chains,
                                    wrist_rpy_start=_numbers(start_rpy, 3, "--start-rpy"), density_kg_m3=density, rank=rank)
    check_request(scene, settings)
    if verify:
        from synergrasp.robot.verify import VerifySettings, verified_plan

        shown = sys.stdout.isatty() and not json_out
        with console.status("checking candidate plans in MuJoCo (seconds to a minute)") if shown else nullcontext():
            result = verified_plan(scene, syn, settings, VerifySettings(runs=verify_runs))
    else:
        result = plan(scene, syn, settings)
    for note in result.warnings:
        err_console.print(f"warning: {note}", style="yellow")
    if rrd is not None:
        from synergrasp.viz import recording
        from synergrasp.viz.plan import log_plan

        with recording(rrd, "synergrasp-synthesize") as rec:
            log_plan(rec, result)
    save_plan(out, result)  # last: the plan is the unit, its .rrd is complete when it exists
    summary = {
        "plan": str(out),
        "object": result.object["name"],
        "quality": result.quality,
        "collision_free": result.collision_free,
        "contacts": result.contacts,
        "epsilon": result.epsilon,
        "grasp_type": result.grasp_type,
        "holds": result.selection["holds"],
        "grasp_held_as": result.selection["kind"],
        "hold_margin": result.hold_margin,
        "wrist_world": result.wrist_world,
        "timings": result.timings,
        "verification": result.verification.to_dict() if result.verification else None,
    }
    if json_out:
        emit_json(summary)
        return
    w = result.wrist_world
    rows = {
        "object": f"{summary['object']} ({result.object['kind']}) at {[round(v, 3) for v in result.object['centre']]} m",
        "Q (eq. 2)": f"{result.quality:.3f}  (α = {result.alpha} m, {iterations} iterations)",
        "final choice": _choice(result.selection),
        "bounds": bounds + ("" if distance_m is None else f", hand–object distance {distance_m * 100:.1f} cm (Case 1)"),
        "collision-free": result.collision_free,
        "closed contacts": f"{result.contacts}: {', '.join(c['link'] for c in result.closed_contacts) or '-'}",
        "epsilon": f"{result.epsilon:.4f}",
        "grasp type": result.grasp_type,
        "amplitudes": ", ".join(f"{a:.3f}" for a in result.amplitudes),
        "wrist xyz (m)": ", ".join(f"{v:.3f}" for v in w["xyz"]),
        "wrist rpy (deg)": ", ".join(f"{math.degrees(v):.1f}" for v in w["rpy"]),
        **({"verified in simulation": _verified(result.verification)} if result.verification else {}),
        "time (ms)": ", ".join(f"{k.removesuffix('_ms')} {v:.1f}" for k, v in result.timings.items() if "cpu" not in k),
        "plan": str(out),
    }
    console.print(key_value_table("synthesize", rows))
