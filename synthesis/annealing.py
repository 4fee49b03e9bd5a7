"""Simulated annealing over x = (a₁, a₂, x, y, z, roll, pitch, yaw), the paper's search.

Schedule (Ingber's very fast simulated re-annealing, VFSR):

- start temperature eq. 5, T_in = (Q_start/2 − Q_start)/ln(0.1/0.9): a move that worsens Q by half
  of Q_start is accepted with probability 0.1/0.9 at the start; or a fixed 100; or ``vector``
  (eq. 5 for acceptance plus per-variable generating temperatures from the sensitivity of Q at the
  start, Ingber's re-annealing rule: insensitive variables get broader steps);
- cooling T_k = T_in·exp(−c·k^(1/D)) with D the number of free variables (8; 2 with a fixed wrist)
  and c = ln(1000)/N^(1/D), so T falls to 1e-3·T_in exactly at the last iteration N. GraspIt!'s
  c = 7 is tuned for 40,000+ steps: with it T_1 = e^−7·T_in ≈ 9e-4·T_in, below the final target
  already at the first step, so a 1000-iteration chain would freeze at once (a greedy descent).
  For N = 1000, D = 8, c = ln(1000)/1000^(1/8) ≈ 2.91;
- neighbours from Ingber's generating distribution per variable, y = sgn(u−½)·t·((1+1/t)^|2u−1| − 1),
  scaled by the variable's range, with generating temperature t_k = t₀·exp(−c·k^(1/D)), t₀ = 1;
  a component that leaves its bounds is redrawn, so every sample lies inside the bounds; an
  amplitude pair in a cell of the set's self-collision map (synergrasp/robot_hand/free_region.py) that collides at all four
  corners is redrawn too, so neighbours are drawn from the free region;
- a colliding neighbour is redrawn up to ``max_redraws`` times (GraspIt! does the same), each
  redraw with halved generating temperatures (beyond GraspIt!: near contact, where the optimum lies,
  shorter steps are the ones that stay free); if all draws collide the chain stays put. The chain
  never enters a colliding state. One iteration evaluates Q of one collision-free candidate (none
  if every draw collided); colliding draws only cost a collision check and are counted apart;
- besides its best state the chain keeps the ``keep`` best *distinct* collision-free candidates it
  evaluated (no two closer than ``min_separation`` of every free variable's range, max norm), for the
  planner's success-aware final choice (planner.py): the search itself still minimises eq. 2 alone.

The sequential chain is compiled (numba, _kernels.py) for analytic objects. :func:`anneal_batched` runs many
chains at once with numpy (and serves meshes, whose signed distance is not compiled).
:meth:`Problem.evaluate` is the fully vectorised numpy evaluation (meshes, tests); the compiled
kernels agree with it (tests/synthesis/test_synthesis_kernels.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from synergrasp.checks import check_fields
from synergrasp.errors import SynthesisError
from synergrasp.robot_hand.free_region import FreeRegion, free_region
from synergrasp.robot_hand.model import FINGERS, HandModel
from synergrasp.synergies import Synergies
from synergrasp.synthesis._kernels import (
    BOUND_REDRAWS, REDRAW_SHRINK, Kernel, _chain_nb, _propose_batch_nb, _seed_nb, evaluate_nb,
)
from synergrasp.synthesis.bounds import Bounds
from synergrasp.synthesis.collisions import CollisionSettings, check
from synergrasp.synthesis.objects import Scene, pack_solids
from synergrasp.synthesis.quality import quality
from synergrasp.synthesis.variables import AMPLITUDES, N_VARIABLES, WRIST_RPY, WRIST_XYZ

@dataclass(frozen=True)
class AnnealSettings:
    iterations: int = 1000
    temperature: Literal["eq5", "100", "vector"] = "eq5"
    final_ratio: float = 1e-3        # T_N / T_in
    cooling_c: float | None = None   # None: ln(1/final_ratio)/N^(1/D)
    dimension: int | None = None     # D; None: the number of free variables
    max_redraws: int = 5             # colliding neighbours redrawn per iteration (5: same Q as 10, 25 % faster)
    energy_scale: float = 1.0        # Q is multiplied by this in the acceptance test (GraspIt!: 1e-6)
    fixed_t0: float | None = None    # start temperature overriding eq. 5 (GraspIt!: 1e6)
    start_tries: int = 2000          # uniform draws to find a collision-free start
    keep: int = 16                   # best distinct collision-free candidates remembered
    min_separation: float = 0.05     # of each free variable's range (max norm): what "distinct" means

    def __post_init__(self):
        check_fields(self, SynthesisError, positive=("final_ratio", "cooling_c", "energy_scale", "fixed_t0"), non_negative=("min_separation",),
              fractions=("final_ratio",), at_least={"iterations": 1, "dimension": 1, "max_redraws": 0, "start_tries": 1, "keep": 1})


def _start_temperature(q_start: float) -> float:
    """Eq. 5: T_in = (Q_start/2 − Q_start)/ln(0.1/0.9)."""
    return (q_start / 2 - q_start) / math.log(0.1 / 0.9)


def _cooling_constant(iterations: int, dimension: int, final_ratio: float = 1e-3) -> float:
    """c such that exp(−c·N^(1/D)) = final_ratio."""
    return math.log(1.0 / final_ratio) / iterations ** (1.0 / dimension)


@dataclass
class Problem:
    """What a chain searches: the hand, the synergies, the scene, the bounds and which variables move."""

    hand: HandModel
    synergies: Synergies
    scene: Scene
    bounds: Bounds
    free: np.ndarray                 # (8,) bool
    x0: np.ndarray                   # (8,) start (fixed variables keep their value)
    alpha: float = 0.05
    collision: CollisionSettings = field(default_factory=CollisionSettings)

    def __post_init__(self):
        self.free = np.asarray(self.free, dtype=bool)
        self.x0 = np.asarray(self.x0, dtype=float)
        self.mean = np.ascontiguousarray(self.synergies.mean, dtype=float)
        self.eig = np.ascontiguousarray(self.synergies.eigengrasps[:2], dtype=float)
        self.packed = pack_solids(self.scene.solids())
        self.region = free_region(self.synergies, self.hand, self.collision.tolerance)
        self.compiled = True    # every solid, a mesh too (its distance field), has a compiled signed distance

    def evaluate(self, X) -> tuple[np.ndarray, np.ndarray]:
        """(Q (N,), collides (N,)) of candidates X (N, 8), vectorised with numpy."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        q = self.hand.clamp(self.mean + X[:, AMPLITUDES] @ self.eig)
        pose = self.hand.forward(q, X[:, WRIST_XYZ], X[:, WRIST_RPY])
        hit = check(self.hand, pose, self.scene, self.collision).collides
        return quality(self.scene.target, pose.contacts, pose.normals, self.alpha), hit

    def costs(self, X) -> np.ndarray:
        """Q (N,) of candidates X (N, 8), +inf where they collide: compiled for analytic scenes, numpy for meshes."""
        X = np.ascontiguousarray(np.atleast_2d(X), dtype=float)
        if self.compiled:
            return evaluate_nb(X, self.kernel())
        Q, hit = self.evaluate(X)
        return np.where(hit, np.inf, Q)

    def kernel(self) -> Kernel:
        h = self.hand
        return Kernel(self.mean, self.eig, h.lower, h.upper, h.base_R, h.base_p, h.lengths, float(h.radius),
                      h.palm_contact, h.palm_centre, h.palm_half, h.palm_samples, self.packed, float(self.alpha),
                      float(self.collision.tolerance), *self.region.kernel_arrays())


@dataclass
class AnnealResult:
    x: np.ndarray          # (8,) best candidate
    q: float               # its Q
    trace: np.ndarray      # (N,) best Q after each iteration
    q_start: float
    t_in: float
    cooling_c: float
    dimension: int
    collision_draws: int   # colliding neighbours drawn (and redrawn)
    accepted: int
    chain_q: np.ndarray | None = None  # (chains,) best Q of each chain (batched mode)
    kept_x: np.ndarray | None = None   # (K, 8) best distinct collision-free candidates, best first
    kept_q: np.ndarray | None = None   # (K,) their Q


# --- set-up shared by both modes ------------------------------------------------------------------------


def _schedule(problem: Problem, settings: AnnealSettings) -> tuple[int, float]:
    dim = settings.dimension or int(problem.free.sum())
    if dim < 1:
        raise SynthesisError("nothing to search: every variable is fixed")
    c = settings.cooling_c if settings.cooling_c is not None else _cooling_constant(settings.iterations, dim, settings.final_ratio)
    return dim, c


def _collision_free_start(problem: Problem, settings: AnnealSettings, rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """The start x0 clipped into the bounds; if it collides, the first collision-free uniform draw
    that keeps the start's wrist orientation (the paper's Table II start must keep its say), and only
    when none does, the first collision-free draw of every free variable."""
    lo, hi = problem.bounds.lower, problem.bounds.upper
    x = np.clip(problem.x0, lo, hi)
    q0 = float(problem.costs(x)[0])
    if np.isfinite(q0):
        return x, q0
    batch = 200
    keep_orientation = problem.free.copy()
    keep_orientation[WRIST_RPY] = False
    for redrawn in (keep_orientation, problem.free):
        for start in range(0, settings.start_tries, batch):
            X = np.where(redrawn, rng.uniform(lo, hi, (batch, N_VARIABLES)), x)
            Q = problem.costs(X)
            ok = np.flatnonzero(np.isfinite(Q))
            if ok.size:
                return X[ok[0]], float(Q[ok[0]])
    return _free_region_start(problem, settings, rng)


def _free_region_start(problem: Problem, settings: AnnealSettings, rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """The first collision-free draw with the amplitudes from the set's self-collision-free region
    (synergrasp/robot_hand/free_region.py, mapped once per set) and the other free variables uniform; when there is none,
    a SynthesisError whose one line says what collides with what, where, and what to change."""
    lo, hi = problem.bounds.lower, problem.bounds.upper
    region = problem.region
    x = np.clip(problem.x0, lo, hi)
    batch = 200
    drawn = []
    if problem.free[AMPLITUDES].any() and not region.empty_within(lo[AMPLITUDES], hi[AMPLITUDES]):
        for _ in range(0, settings.start_tries, batch):
            X = np.where(problem.free, rng.uniform(lo, hi, (batch, N_VARIABLES)), x)
            X[:, AMPLITUDES] = np.where(problem.free[AMPLITUDES], region.sample(rng, batch, lo[AMPLITUDES], hi[AMPLITUDES]),
                                        X[:, AMPLITUDES])
            Q = problem.costs(X)
            ok = np.flatnonzero(np.isfinite(Q))
            if ok.size:
                return X[ok[0]], float(Q[ok[0]])
            drawn.append(X)
    raise SynthesisError(_describe_failure(problem, region, np.concatenate(drawn) if drawn else x[None], settings.start_tries))


def _temperatures(problem: Problem, settings: AnnealSettings, x0: np.ndarray, q0: float) -> tuple[float, np.ndarray]:
    if settings.fixed_t0 is not None:
        t_in = settings.fixed_t0
    elif settings.temperature == "100":
        t_in = 100.0
    else:
        t_in = _start_temperature(q0)
    gen_t0 = np.ones(8)
    if settings.temperature == "vector":
        gen_t0 = _sensitivity_temperatures(problem, x0)
    return max(t_in, 1e-9), gen_t0


def _sensitivity_temperatures(problem: Problem, x0: np.ndarray, step: float = 0.01) -> np.ndarray:
    """Ingber's re-annealing rule at x0: t_i ∝ s_max/s_i (insensitive variables step wider), at most 1.

    s_i = |∂Q/∂x_i|·(range_i), by central differences of ``step`` of each range; colliding probes
    and zero sensitivities count as the least sensitive.
    """
    span = problem.bounds.upper - problem.bounds.lower
    s = np.zeros(8)
    for i in np.flatnonzero(problem.free):
        h = np.zeros(8)
        h[i] = step * span[i]
        X = np.stack([problem.bounds.clip(x0 + h), problem.bounds.clip(x0 - h)])
        Q = problem.costs(X)
        if np.all(np.isfinite(Q)):
            s[i] = abs(Q[0] - Q[1]) / (2 * step)
    pos = s[s > 0]
    if pos.size == 0:
        return np.ones(8)
    s = np.where(s > 0, s, pos.min())
    # s_max/s_i rescaled so the least sensitive variable has t = 1 (Ingber's t ≤ 1 range)
    return np.clip(s.min() / s, 0.05, 1.0)


def anneal(problem: Problem, settings: AnnealSettings = AnnealSettings(), seed: int = 0) -> AnnealResult:
    """One sequential chain (compiled for analytic objects); deterministic for a seed."""
    if not problem.compiled:
        return anneal_batched(problem, settings, chains=1, seed=seed)
    rng = np.random.default_rng(seed)
    dim, c = _schedule(problem, settings)
    x0, q0 = _collision_free_start(problem, settings, rng)
    t_in, gen_t0 = _temperatures(problem, settings, x0, q0)
    best, best_q, trace, hits, accepted, kept_x, kept_q = _chain_nb(
        x0, q0, problem.bounds.lower, problem.bounds.upper, problem.free, int(settings.iterations), t_in, gen_t0,
        c, float(dim), int(settings.max_redraws), float(settings.energy_scale), int(rng.integers(2**31 - 1)),
        max(1, int(settings.keep)), float(settings.min_separation), problem.kernel(),
    )
    filled = np.isfinite(kept_q)
    order = np.argsort(kept_q[filled], kind="stable")
    return AnnealResult(best, float(best_q), trace, q0, t_in, c, dim, int(hits), int(accepted),
                        kept_x=kept_x[filled][order], kept_q=kept_q[filled][order])


def _ingber(t: np.ndarray, u: np.ndarray) -> np.ndarray:
    y = t * ((1.0 + 1.0 / t) ** np.abs(2.0 * u - 1.0) - 1.0)
    return np.where(u < 0.5, -y, y)


def _components(X, lo, hi, todo, gen_t, rng):
    """Ingber's draws about X (N, 8) of the components ``todo`` (N, 8) bool, redrawn while they leave [lo, hi]."""
    span = hi - lo
    out = X.copy()
    todo = todo.copy()
    for _ in range(BOUND_REDRAWS):
        if not todo.any():
            break
        v = X + _ingber(np.broadcast_to(gen_t, X.shape), rng.random(X.shape)) * span
        ok = todo & (v >= lo) & (v <= hi)
        out[ok] = v[ok]
        todo &= ~ok
    if todo.any():
        out[todo] = np.clip(v, lo, hi)[todo]
    return out


def _neighbours(X, lo, hi, free, gen_t, rng, region: FreeRegion):
    """The numpy twin of ``_neighbour_nb`` over the rows of X (N, 8): inside the bounds, the amplitudes
    in ``region``'s open cells (redrawn, then the current pair kept)."""
    out = _components(X, lo, hi, np.broadcast_to(free, X.shape), gen_t, rng)
    if not free[AMPLITUDES].any():
        return out
    amplitudes = np.zeros(N_VARIABLES, dtype=bool)
    amplitudes[AMPLITUDES] = free[AMPLITUDES]
    moved = np.flatnonzero(amplitudes)
    for _ in range(BOUND_REDRAWS):
        closed = np.flatnonzero(~region.open(out[:, AMPLITUDES]))
        if not closed.size:
            return out
        drawn = _components(X[closed], lo, hi, np.broadcast_to(amplitudes, (closed.size, N_VARIABLES)), gen_t, rng)
        out[np.ix_(closed, moved)] = drawn[:, moved]
    closed = ~region.open(out[:, AMPLITUDES])
    out[closed, AMPLITUDES] = X[closed, AMPLITUDES]
    return out


def _propose(problem: Problem, cur, gen_t, max_redraws, rng):
    """The numpy twin of ``_kernels._propose_batch_nb`` (meshes)."""
    lo, hi = problem.bounds.lower, problem.bounds.upper
    cand = _neighbours(cur, lo, hi, problem.free, gen_t, rng, problem.region)
    qn = np.full(cur.shape[0], np.inf)
    todo = np.ones(cur.shape[0], dtype=bool)
    hits = 0
    for redraw in range(max_redraws + 1):
        idx = np.flatnonzero(todo)
        if idx.size == 0:
            break
        if redraw > 0:
            cand[idx] = _neighbours(cur[idx], lo, hi, problem.free, gen_t * REDRAW_SHRINK**redraw, rng, problem.region)
        qn[idx] = problem.costs(cand[idx])
        hit = ~np.isfinite(qn[idx])
        hits += int(hit.sum())
        todo[idx] = hit
    return cand, qn, hits


def anneal_batched(problem: Problem, settings: AnnealSettings = AnnealSettings(), chains: int = 64, seed: int = 0) -> AnnealResult:
    """``chains`` independent chains run in lock-step: each iteration proposes a collision-free
    neighbour for every chain in one call (compiled over the batch for analytic objects, numpy
    arrays for meshes), then accepts, tracks bests and traces with numpy array operations.

    Same schedule, neighbours, redraw and acceptance rules as :func:`anneal`; the result is the best
    chain's, and the kept candidates are every chain's best, best first. Deterministic for a seed.
    """
    rng = np.random.default_rng(seed)
    dim, c = _schedule(problem, settings)
    x0, q0 = _collision_free_start(problem, settings, rng)
    t_in, gen_t0 = _temperatures(problem, settings, x0, q0)
    lo, hi = problem.bounds.lower, problem.bounds.upper
    cur = np.repeat(x0[None, :], chains, 0)
    cur_q = np.full(chains, q0)
    best, best_q = cur.copy(), cur_q.copy()
    trace = np.empty(settings.iterations)
    hits = accepted = 0
    if problem.compiled:
        _seed_nb(int(rng.integers(2**31 - 1)))
        kernel = problem.kernel()
    for k in range(1, settings.iterations + 1):
        decay = math.exp(-c * k ** (1.0 / dim))
        temp = t_in * decay
        if problem.compiled:
            cand, qn, h = _propose_batch_nb(cur, lo, hi, problem.free, gen_t0, decay, int(settings.max_redraws), kernel)
        else:
            cand, qn, h = _propose(problem, cur, gen_t0 * decay, settings.max_redraws, rng)
        hits += h
        dq = (qn - cur_q) * settings.energy_scale
        with np.errstate(over="ignore", invalid="ignore"):
            take = np.isfinite(qn) & ((dq <= 0) | (rng.random(chains) < np.exp(-np.maximum(dq, 0) / temp)))
        cur[take], cur_q[take] = cand[take], qn[take]
        accepted += int(take.sum())
        better = cur_q < best_q
        best[better], best_q[better] = cur[better], cur_q[better]
        trace[k - 1] = best_q.min()
    i = int(np.argmin(best_q))
    order = np.argsort(best_q, kind="stable")
    return AnnealResult(best[i], float(best_q[i]), trace, q0, t_in, c, dim, hits, accepted, chain_q=best_q,
                        kept_x=best[order], kept_q=best_q[order])


def _interval(lo: float, hi: float) -> str:
    return f"[{lo:.2f}, {hi:.2f}]"


def _describe_failure(problem, region: FreeRegion, X: np.ndarray, tries: int) -> str:
    """The one line of a failed start: what the drawn candidates X (N, 8) collide with, and what to change."""
    lo, hi = problem.bounds.lower, problem.bounds.upper
    box = f"a1 ∈ {_interval(lo[0], hi[0])}, a2 ∈ {_interval(lo[1], hi[1])} rad"
    if region.empty_within(lo[AMPLITUDES], hi[AMPLITUDES]):
        return (f"no collision-free start: the hand collides with itself at every amplitude pair inside {box} "
                f"({region.describe()} of the set's box), far from any object; map the set kinematically "
                "(--mapping kinematic) or narrow its amplitude_limits to where the hand is free")
    hand, scene, tol = problem.hand, problem.scene, problem.collision.tolerance
    q = hand.clamp(problem.mean + X[:, AMPLITUDES] @ problem.eig)
    pose = hand.forward(q, X[:, WRIST_XYZ], X[:, WRIST_RPY])
    report = check(hand, pose, scene, problem.collision)
    seg = pose.segments
    table = (seg[..., 2].min(axis=(-1, -2)) - hand.radius < -tol) | (report.palm_table < -tol)
    solid_links = report.link_solid < -tol
    solid = solid_links.any(axis=1) | (report.palm_solid < -tol)
    itself = report.collides & ~solid & ~table
    parts = [FINGERS[k] for k in range(5)] + ["palm"]
    hits = np.concatenate([solid_links.reshape(-1, 5, 3).any(axis=2), (report.palm_solid < -tol)[:, None]], axis=1)
    worst = [parts[k] for k in np.argsort(-hits.sum(axis=0))[:2] if hits[:, k].any()]
    name = getattr(scene, "name", None) or scene.target.kind
    return (f"no collision-free start in {tries} draws inside the bounds: the hand is free of itself in "
            f"{100 * (1 - region.fraction):.0f} % of the set's amplitude box ({box}), but there every draw meets the "
            f"{name} or its stand ({100 * solid.mean():.0f} %{', mostly the ' + ' and '.join(worst) if worst else ''}), "
            f"the table ({100 * table.mean():.0f} %) or itself ({100 * itself.mean():.0f} %), with the wrist at "
            f"x ∈ {_interval(lo[2], hi[2])}, y ∈ {_interval(lo[3], hi[3])}, z ∈ {_interval(lo[4], hi[4])} m; "
            "widen the wrist's bounds (--bounds wide, --distance none), move the object (--at) or use a set that opens the hand more")
