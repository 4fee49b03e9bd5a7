"""Grasp planning end to end: bounds, annealing, closing, ε and the plan (docs/formats.md).

The annealing minimises eq. 2; the final choice is success-aware (selection.py): of the chain's
best distinct collision-free states, the best-Q one whose closed grasp holds (a palm grasp, else
≥ 3 contacts with the thumb opposing and ε > 0). When none of a chain's states holds, another
chain is annealed from the same start with the next seed (``restarts`` at most; seed ``s + 7919·k``
for the k-th), and the first chain whose choice holds gives the plan; if none does, the best-Q
state over all chains is kept, with a warning in the plan (its ``warnings``, logged at INFO).

The free-wrist mode is the paper's (eigengrasp amplitudes and wrist searched together); the
fixed-wrist mode is Ciocarlie & Allen's eigengrasp planner (only the amplitudes, the wrist given).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from synergrasp.checks import check_fields
from synergrasp.errors import SynthesisError
from synergrasp.hardware import default_mount, default_robot_base
from synergrasp.robot_hand.model import CONTACT_NAMES, JOINT_NAMES, HandModel, hand_model
from synergrasp.rotations import matrix_to_rpy, pose_matrix, rpy_to_matrix
from synergrasp.synergies import ROBOT_HAND, Synergies
from synergrasp.synthesis.annealing import AnnealSettings, Problem, anneal, anneal_batched
from synergrasp.synthesis.bounds import Bounds, table_one
from synergrasp.synthesis.closing import ClosingSettings
from synergrasp.synthesis.collisions import CollisionSettings, check
from synergrasp.synthesis.epsilon import EpsilonSettings, grasp_type
from synergrasp.synthesis.objects import Scene
from synergrasp.synthesis.plan import DEFAULT_DENSITY_KG_M3, GraspPlan, check_density
from synergrasp.synthesis.quality import quality
from synergrasp.synthesis.variables import AMPLITUDES, N_VARIABLES, WRIST_RPY, WRIST_XYZ
from synergrasp.synthesis.selection import SelectionSettings, holding

_log = logging.getLogger(__name__)

DEFAULT_SYNERGIES = Path(__file__).resolve().parent / "data" / "default_synergies.json"


#: Seed offset of each further chain (a prime, so restarts of nearby seeds do not share chains).
RESTART_SEED_STEP = 7919


#: The annealing's and the final choice's settings a plan file records, flat beside the planner's own.
ANNEAL_FIELDS = ("iterations", "temperature", "max_redraws", "keep", "min_separation")
SELECTION_FIELDS = ("max_closings", "max_epsilon", "opposition_angle", "rank")
#: The plan file's ``settings`` record (docs/formats.md), in the file's order.
RECORD_FIELDS = ("iterations", "seed", "bounds", "distance_m", "temperature", "alpha", "fixed_wrist", "wrist_rpy_start",
                 "chains", "max_redraws", "tolerance", "friction", "density_kg_m3", "restarts", "keep", "min_separation",
                 "max_closings", "max_epsilon", "opposition_angle", "rank", "robot_base_world", "mount")


@dataclass(frozen=True)
class PlannerSettings:
    seed: int = 0
    bounds: Literal["reconstructed", "paper", "wide"] = "reconstructed"   # paper: Table I literally (bounds.py)
    # Case 1 hand–object distance along X (bounds.py); None: Table I's whole x interval. None by
    # measurement on the robot (the shipped synergies, the MuJoCo executor, seeds 1–10 of the ball and
    # the cylinder): 4 cm holds the objects at the fingertips, 16 cm along the fingers, where nothing
    # but the thumb opposes them and the closing fingers push the ball off its stand: 6 of 20 plans
    # lifted. The whole interval (with the object's top as the z bound, bounds.py) admits palm
    # grasps, and with the palm-grasp choice (selection.py) and restarts 14 of 20 lifted (ball 10,
    # cylinder 4). Force closure of the planner's own closing favours 4 cm (bench synth, 20 seeds
    # each: 0.85 of the plans against 0.125), but it predicts a lift poorly (selection.py).
    distance_m: float | None = None
    alpha: float = 0.05                           # m, eq. 2
    fixed_wrist: tuple[float, ...] | None = None  # (x, y, z, roll, pitch, yaw) world, m / rad
    wrist_rpy_start: tuple[float, float, float] | None = None  # None: the synergies' (Table II)
    chains: int = 0                               # 0: one compiled chain; n > 0: n chains batched with numpy
    tolerance: float = 0.001                      # m of interpenetration allowed
    # ε's Coulomb coefficient: conservative for rubber pads on plastic (0.5–1.0); the simulation uses
    # 1.0, and force closure at 0.5 implies it at 1.0
    friction: float = 0.5
    density_kg_m3: float = DEFAULT_DENSITY_KG_M3  # the object's, for its simulated mass (stored in the plan)
    restarts: int = 9                             # chains annealed after the first when no choice holds
    robot_base_world: dict = field(default_factory=default_robot_base)
    mount: list = field(default_factory=lambda: default_mount().tolist())   # hand on flange (4, 4)
    # each chain (iterations, temperature, redraws, the best distinct states it keeps) and the final
    # choice among those states (selection.py)
    anneal: AnnealSettings = field(default_factory=AnnealSettings)
    selection: SelectionSettings = field(default_factory=SelectionSettings)

    def __post_init__(self):
        check_fields(self, SynthesisError, positive=("alpha", "friction", "density_kg_m3"), non_negative=("distance_m", "tolerance"), at_least={"chains": 0, "restarts": 0})

    @classmethod
    def flat(cls, **values) -> PlannerSettings:
        """Settings from flat names, as the CLI and a plan's record spell them (``iterations=300``
        goes to ``anneal``, ``max_closings=1`` to ``selection``)."""
        anneal = {k: values.pop(k) for k in ANNEAL_FIELDS if k in values}
        selection = {k: values.pop(k) for k in SELECTION_FIELDS if k in values}
        return cls(**values, anneal=AnnealSettings(**anneal), selection=SelectionSettings(**selection))

    def record(self) -> dict:
        """The plan file's flat ``settings`` record of these settings (RECORD_FIELDS, in order)."""
        own = asdict(self)
        merged = own | own.pop("anneal") | own.pop("selection")
        return {k: merged[k] for k in RECORD_FIELDS}


def load_synergies(path: str | Path | None = None) -> Synergies:
    """The synergies file at ``path``, or the package's default set; checked against this hand."""
    return usable_synergies(Synergies.load(path or DEFAULT_SYNERGIES))


def _check_synergies(synergies: Synergies) -> None:
    """Raise :class:`SynthesisError` unless the synergies are for this hand, in its joint order."""
    if synergies.hand != ROBOT_HAND:
        raise SynthesisError(f"the synergies are for hand {synergies.hand!r}, not {ROBOT_HAND!r}")
    if list(synergies.joint_names) != JOINT_NAMES:
        raise SynthesisError(f"the synergies' joints do not match {ROBOT_HAND}'s 15 joints ({', '.join(JOINT_NAMES[:3])}, ...)")


def usable_synergies(syn: Synergies) -> Synergies:
    """``syn`` when synthesis can use it (this hand's joints, at least two eigengrasps)."""
    _check_synergies(syn)
    if syn.n_components < 2:
        raise SynthesisError("synthesis needs at least two eigengrasps")
    return syn


def build_problem(scene: Scene, synergies: Synergies, settings: PlannerSettings, hand: HandModel | None = None) -> tuple[Problem, list[str]]:
    """The annealing problem and the warnings raised while setting it up."""
    hand = hand or hand_model()
    _check_synergies(synergies)
    notes: list[str] = []
    limits = synergies.amplitude_limits[:2]
    if settings.fixed_wrist is not None:
        wrist = np.asarray(settings.fixed_wrist, dtype=float)
        if wrist.shape != (6,) or not np.all(np.isfinite(wrist)):
            raise SynthesisError("--fixed-wrist needs six finite numbers x,y,z,roll,pitch,yaw")
        bounds = Bounds(np.concatenate([limits[:, 0], wrist]), np.concatenate([limits[:, 1], wrist]), "fixed-wrist")
        free = np.zeros(N_VARIABLES, dtype=bool)
        free[AMPLITUDES] = True
        x0 = np.concatenate([[0.0, 0.0], wrist])
    else:
        bounds = table_one(scene.target, hand.l_hand, hand.h_hand, limits, settings.bounds, distance=settings.distance_m,
                           l_palm=hand.l_palm)
        rpy = np.asarray(settings.wrist_rpy_start if settings.wrist_rpy_start is not None else synergies.wrist_rpy_start, float)
        clipped = np.clip(rpy, bounds.lower[WRIST_RPY], bounds.upper[WRIST_RPY])
        if not np.allclose(clipped, rpy):
            notes.append(f"start wrist orientation {np.round(rpy, 3).tolist()} rad lies outside the {bounds.mode} bounds; "
                         f"clipped to {np.round(clipped, 3).tolist()}")
        x0 = np.concatenate([[0.0, 0.0], (bounds.lower[WRIST_XYZ] + bounds.upper[WRIST_XYZ]) / 2, clipped])
        free = np.ones(N_VARIABLES, dtype=bool)
    x0[AMPLITUDES] = np.clip(x0[AMPLITUDES], limits[:, 0], limits[:, 1])
    problem = Problem(hand, synergies, scene, bounds, free, x0, settings.alpha, CollisionSettings(settings.tolerance))
    return problem, notes


def _joints(q: np.ndarray) -> dict:
    return {n: float(v) for n, v in zip(JOINT_NAMES, q)}


def wrist_in_robot_base(xyz, rpy, robot_base_world: dict) -> dict:
    """The hand frame's pose in the robot base frame, from its pose in the world."""
    world_base = pose_matrix(robot_base_world["xyz"], robot_base_world["rpy"])
    base_hand = np.linalg.solve(world_base, pose_matrix(xyz, rpy))
    return {"xyz": base_hand[:3, 3].tolist(), "rpy": matrix_to_rpy(base_hand[:3, :3]).tolist()}


def candidates(scene: Scene, synergies: Synergies, settings: PlannerSettings | None = None,
               hand: HandModel | None = None, every: bool = False) -> Iterator[GraspPlan]:
    """Grasp plans (not yet written) for every state whose grasp holds, best choice first.

    Chain after chain (the first, then up to ``restarts`` more, each annealed only when the states of
    those before are used up), each chain's holding states in the order of the final choice
    (selection.py); last, when ``restarts`` chains are used up, the best-Q state over all chains with
    a warning that none held. :func:`plan` is the first of them; a consumer that checks each
    candidate further (a lift in simulation, robot/verify.py) takes the next. ``every``: the first
    chain's closed states only, all of them in the final choice's order, holding or not (a study of
    the choice itself, bench synth).
    """
    settings = settings or PlannerSettings()
    check_density(settings.density_kg_m3)
    started, started_cpu = time.perf_counter(), time.thread_time()
    hand = hand or hand_model()
    problem, notes = build_problem(scene, synergies, settings, hand)
    for note in notes:
        _log.info(note)
    closing = ClosingSettings(collision=CollisionSettings(settings.tolerance))
    mass = scene.target.volume * settings.density_kg_m3
    field = getattr(scene.target, "field", None)      # a mesh's distance field: built (or read) when it was loaded
    spent = {"anneal_ms": 0.0, "anneal_cpu_ms": 0.0, "closing_ms": 0.0, "epsilon_ms": 0.0, "closing_cpu_ms": 0.0,
             "epsilon_cpu_ms": 0.0, "hold_ms": 0.0, "hold_cpu_ms": 0.0, "closings": 0, "epsilon_evaluations": 0,
             "field_ms": 1e3 * field.build_s if field is not None else 0.0,
             "field_cpu_ms": 1e3 * field.build_cpu_s if field is not None else 0.0,
             "started": started, "started_cpu": started_cpu}
    fallbacks = []
    for k in range(1 + max(0, settings.restarts)):
        t0, c0 = time.perf_counter(), time.thread_time()
        seed = settings.seed + RESTART_SEED_STEP * k
        if settings.chains > 0:
            result = anneal_batched(problem, settings.anneal, chains=settings.chains, seed=seed)
        else:
            result = anneal(problem, settings.anneal, seed=seed)
        spent["anneal_ms"] += 1e3 * (time.perf_counter() - t0)
        spent["anneal_cpu_ms"] += 1e3 * (time.thread_time() - c0)
        before = dict(spent)
        for sel in holding(hand, scene, synergies, result.kept_x, closing, EpsilonSettings(settings.friction),
                           settings.selection, mass):
            for key in ("closing_ms", "epsilon_ms", "closing_cpu_ms", "epsilon_cpu_ms", "hold_ms", "hold_cpu_ms",
                        "closings", "epsilon_evaluations"):
                spent[key] = before[key] + getattr(sel, key)
            if sel.holds or every:
                yield _grasp_plan(problem, settings, hand, synergies, scene, result, sel, seed, k + 1, spent, notes)
            else:
                fallbacks.append((result, sel, seed))
        if every:
            return
    # rules: one fallback per chain, its best Q; hold: every state that does not hold, the best margin wins
    result, sel, seed = min(fallbacks, key=lambda f: (f[0].q,) if settings.selection.rank == "rules" else (-f[1].margin, f[0].q))
    notes = notes + [f"none of the best distinct states of {len(fallbacks)} chains closed to a grasp that holds (a palm "
                     f"grasp, or ≥ 3 contacts with the thumb opposing and ε > 0): kept the best Q (ε = {sel.epsilon:.3g})"]
    _log.info(notes[-1])
    yield _grasp_plan(problem, settings, hand, synergies, scene, result, sel, seed, len(fallbacks), spent, notes)


def plan(scene: Scene, synergies: Synergies, settings: PlannerSettings | None = None, hand: HandModel | None = None) -> GraspPlan:
    """Synthesise a grasp of ``scene``'s object: the plan (not yet written)."""
    return next(candidates(scene, synergies, settings, hand))


def _grasp_plan(problem: Problem, settings: PlannerSettings, hand: HandModel, synergies: Synergies, scene: Scene,
                result, sel, chain_seed: int, chains: int, spent: dict, notes: list[str]) -> GraspPlan:
    x, closed, eps = result.kept_x[sel.index], sel.closed, sel.epsilon
    q = hand.posture(synergies, x[AMPLITUDES] @ np.eye(2, synergies.n_components))
    R = rpy_to_matrix(x[WRIST_RPY])
    t = x[WRIST_XYZ]
    pre = hand.forward_placed(q, R, t)
    post = hand.forward_placed(closed.q, R, t)
    collision_free = not bool(check(hand, pre, scene, CollisionSettings(settings.tolerance)).collides[0])
    q_check = float(quality(scene.target, pre.contacts[0], pre.normals[0], settings.alpha))
    return GraspPlan(
        object=scene.target.to_dict() | {"name": scene.name},
        obstacles=[solid.to_dict() for solid in scene.obstacles],  # the stand: part of the scene for collisions
        amplitudes=x[AMPLITUDES].tolist(),
        wrist_world={"xyz": t.tolist(), "rpy": x[WRIST_RPY].tolist()},
        wrist_robot_base=wrist_in_robot_base(t, x[WRIST_RPY], settings.robot_base_world),
        preshape=_joints(q),
        closed=_joints(closed.q),
        quality=q_check,
        alpha=settings.alpha,
        trace=result.trace.tolist(),
        collision_free=collision_free,
        preshape_contacts=[
            {"name": n, "point": p.tolist(), "normal": v.tolist()} for n, p, v in zip(CONTACT_NAMES, pre.contacts[0], pre.normals[0])
        ],
        closed_contacts=closed.contacts,
        contacts=len(closed.contacts),
        epsilon=eps,
        grasp_type=grasp_type(closed.contacts, post),
        settings={
            **{k: v for k, v in settings.record().items() if k not in ("fixed_wrist", "wrist_rpy_start")},
            "fixed_wrist": None if settings.fixed_wrist is None else list(map(float, settings.fixed_wrist)),
            "wrist_rpy_start": problem.x0[WRIST_RPY].tolist(),
            "bounds_used": problem.bounds.to_dict(),
            "start_temperature": result.t_in,
            "cooling_c": result.cooling_c,
            "dimension": result.dimension,
            "collision_draws": result.collision_draws,  # colliding neighbours drawn and redrawn (collision checks only)
            "accepted_moves": result.accepted,
            # the success-aware final choice (selection.py): rank 0 is the chain's best Q
            "selection": {"rank": sel.index, "holds": sel.holds, "kind": sel.kind, "margin": sel.margin,
                          "best_q": result.q, "kept": len(result.kept_q),
                          "closings": spent["closings"], "epsilon_evaluations": spent["epsilon_evaluations"],
                          "chains": chains, "chain_seed": chain_seed},
            "synergies_source": synergies.source,
        },
        seed=settings.seed,
        warnings=tuple(notes),
        # wall clock, and this thread's CPU time (what one core spends, whatever else runs)
        # closing covers every state closed while choosing (and the cheap filter), epsilon every ε computed
        timings=_timings(spent),
        density_kg_m3=float(settings.density_kg_m3),
        hold_margin=sel.margin,
    )


def _timings(spent: dict) -> dict:
    """The plan's timings (ms): each phase's wall clock and this thread's CPU time; ``setup_ms`` is
    the rest of the wall time since planning began (bounds, start, bookkeeping), so ``field_ms`` (a
    mesh's distance field, built or read from the cache) + anneal + closing + ε + hold + setup = ``total_ms``."""
    phases = ("anneal", "closing", "epsilon", "hold")
    out = {f"{k}{c}_ms": spent[f"{k}{c}_ms"] for c in ("", "_cpu") for k in ("field",) + phases}
    wall = 1e3 * (time.perf_counter() - spent["started"])
    cpu = 1e3 * (time.thread_time() - spent["started_cpu"])
    out["setup_ms"] = max(wall - sum(out[f"{k}_ms"] for k in phases), 0.0)
    out["setup_cpu_ms"] = max(cpu - sum(out[f"{k}_cpu_ms"] for k in phases), 0.0)
    out["total_ms"] = sum(out[f"{k}_ms"] for k in ("field",) + phases + ("setup",))
    out["total_cpu_ms"] = sum(out[f"{k}_cpu_ms"] for k in ("field",) + phases + ("setup",))
    return out
