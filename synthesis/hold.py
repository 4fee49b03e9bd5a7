"""Whether a closed grasp holds its object through the disturbance test, predicted by statics (one LP per grasp).

The model (rigid hand and object, point contacts with Coulomb friction):

- each closed contact i (closing.py: a point p_i on the object's surface, its outward normal n_i, the
  link that touches) pushes on the object with a force f_i inside its friction cone, linearised by
  ``cone_edges`` edges: f_i = Σ_e λ_ie (−n_i + μ t_ie), λ ≥ 0 (Σ_e λ_ie is the normal force). μ is
  the simulation's pad friction (``hardware.PAD_FRICTION``, 1.0);
- a finger's contact forces cost its joints τ_j = a_j · ((p_i − o_j) × f_i) (a_j the joint's axis
  through o_j) for the abduction, MCP, PIP and DIP joints ahead of the touching link. The DIP follows
  the PIP 1:1 through a coupling, so by virtual work the PIP's motor carries τ_pip + τ_dip and the
  coupling τ_dip. The datasheet bounds each: |τ| ≤ 15 N·m (abduction), 1.15 (MCP), 0.6 (PIP motor),
  0.35 (the DIP coupling). The palm is carried by the arm: its forces are not bounded;
- the palm the execution brings in: unless the closed palm already touches the object, the executor
  advances the wrist along the palm's normal after closing until the palm touches (robot/execute.py's
  envelop, at most ``envelop_m``), so such a grasp gets a palm contact where the palm's face first
  meets the object on that path (``envelop_m`` 0: none);
- the load cases are the disturbance test's (robot/execute.py): the object's weight m·g plus a push
  of m·g along +x, −x, +y, −y, +z, −z (world) at its centre of mass; m from the object's volume and
  the plan's density.

The margin k* is the largest load scale k ≤ ``max_load`` for which contact forces within those limits
balance k times every load case (the weight and the pushes scaled together): one LP (HiGHS, through
``scipy.optimize.linprog``) that maximises k over six blocks of cone coefficients, one per case. No
load needs no force, so k = 0 is always feasible and every grasp has a margin: the multiple of its
own weight that the grasp carries through the test. A grasp is predicted to hold when k* ≥ 1
(``required``). Many grasps are solved as one block-diagonal LP (their blocks share nothing, so
maximising the sum of their k maximises each).

Left out, knowingly: the soft pads' torsional friction (the simulation's contacts resist twisting
over a 5 mm patch), so a two-contact pinch is judged without it; the hand controller's own force
distribution (the LP finds the best one); compliance and the hand's motion under load; and contacts
the simulated closing makes that the planner's closing did not (or the reverse).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.optimize import linprog

from synergrasp.errors import SynthesisError
from synergrasp.hardware import PAD_FRICTION, load_hand
from synergrasp.robot_hand.model import FINGERS, HandModel
from synergrasp.synthesis.epsilon import cone_edges

GRAVITY = 9.81   # m/s², MuJoCo's default, the simulation's
#: The disturbance test's push directions (world), in its order.
PUSHES = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=float)
#: The torque rows of one finger: abduction, MCP, the PIP's motor (τ_pip + τ_dip), the DIP coupling.
TORQUE_ROWS = ("abd", "mcp", "pip", "dip")
LINK_PARTS = ("proximal", "medial", "distal")


@dataclass(frozen=True)
class HoldSettings:
    friction: float = PAD_FRICTION   # Coulomb coefficient of the pads on the object
    cone_edges: int = 8
    max_load: float = 10.0           # the margin's cap (object weights): a palm alone carries any load into it
    required: float = 1.0            # the test's push is m·g: a margin of at least this predicts a hold
    envelop_m: float = 0.07          # the executor's palm advance after closing (robot ExecuteSettings.envelop_max_m)

    def __post_init__(self):
        if not (np.isfinite(self.friction) and self.friction > 0):
            raise SynthesisError(f"hold: friction must be positive, got {self.friction}")
        if self.cone_edges < 3:
            raise SynthesisError(f"hold: a friction cone needs at least 3 edges, got {self.cone_edges}")
        if not (np.isfinite(self.max_load) and self.max_load > 0 and 0 < self.required <= self.max_load):
            raise SynthesisError(f"hold: need 0 < required ({self.required}) ≤ max_load ({self.max_load})")
        if not (np.isfinite(self.envelop_m) and self.envelop_m >= 0):
            raise SynthesisError(f"hold: envelop_m must be ≥ 0 m, got {self.envelop_m}")


@dataclass(frozen=True)
class HoldCase:
    """One closed grasp, ready for the LP: contact points (C, 3) m and outward object normals (C, 3),
    the torque maps (C, 20, 3) m (τ = Σ_i maps[i] @ f_i, rows finger by finger in TORQUE_ROWS order),
    the object's mass (kg) and centre of mass (3,) m."""

    points: np.ndarray
    normals: np.ndarray
    torque_maps: np.ndarray
    mass: float
    mass_centre: np.ndarray


def _torque_limits() -> np.ndarray:
    """(20,) N·m: the datasheet's bound on each torque row, finger by finger (TORQUE_ROWS order)."""
    hand = load_hand()
    per_finger = hand.effort.reshape(len(FINGERS), 3)
    return np.concatenate([per_finger, np.full((len(FINGERS), 1), hand.dip_effort)], axis=1).ravel()


def _torque_maps(hand: HandModel, q: np.ndarray, R: np.ndarray, t: np.ndarray, links: list[str],
                 points: np.ndarray) -> np.ndarray:
    """(C, 20, 3) m: row r of map i is a_j × (p_i − o_j) summed over the joints j behind torque row r, so
    the torques the hand spends on contact forces f_i (C, 3) N are Σ_i maps[i] @ f_i (N·m).

    q (15,) rad the closed posture, R (3, 3) and t (3,) the hand's placement, ``links`` each contact's
    link name (``index_distal``, ``palm``: a palm contact costs no joint torque), points (C, 3) world m.
    """
    pose = hand.forward_placed(q, R, t)
    joints, flex = pose.joints[0], pose.flex_axes[0]          # (5, 4, 3) MCP, PIP, DIP, tip; (5, 3)
    abd_axes = (R @ hand.base_R[:, :, 2].T).T                 # (5, 3): abduction turns the finger about its base's z
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    out = np.zeros((len(links), len(FINGERS) * len(TORQUE_ROWS), 3))
    for i, (link, p) in enumerate(zip(links, points)):
        if link == "palm":
            continue
        finger, part = link.split("_")
        f, k = FINGERS.index(finger), LINK_PARTS.index(part)
        row = len(TORQUE_ROWS) * f
        out[i, row + 0] = np.cross(abd_axes[f], p - joints[f, 0])
        out[i, row + 1] = np.cross(flex[f], p - joints[f, 0])
        if k >= 1:
            out[i, row + 2] = np.cross(flex[f], p - joints[f, 1])
        if k == 2:
            dip = np.cross(flex[f], p - joints[f, 2])
            out[i, row + 2] += dip       # the PIP's motor drives the DIP through the coupling
            out[i, row + 3] = dip
    return out


def enveloped(hand: HandModel, target, R: np.ndarray, t: np.ndarray, contacts: list[dict],
              envelop_m: float = HoldSettings.envelop_m, step: float = 0.001) -> list[dict]:
    """``contacts`` with the palm contact the executor's envelop adds (module docstring): if no contact
    is the palm's, the palm's face (its samples) moved along the palm's normal R[:, 1] in ``step``
    (m) steps up to ``envelop_m``; the first sample inside the object gives a palm contact at the
    object's surface point nearest it. ``target`` the object's solid; R (3, 3), t (3,) the hand's
    placement."""
    if envelop_m <= 0 or any(c["link"] == "palm" for c in contacts):
        return contacts
    face = hand.palm_samples[np.isclose(hand.palm_samples[:, 1], hand.palm_centre[1] + hand.palm_half[1])]
    face = face @ R.T + t                                                         # (S, 3) world
    travel = np.arange(0.0, envelop_m + step / 2, step)
    path = face[None] + travel[:, None, None] * R[:, 1]                           # (T, S, 3)
    inside = target.signed_distance(path) <= 0.0
    if not inside.any():
        return contacts
    k = int(np.argmax(inside.any(axis=1)))                                        # the first step that touches
    sample = path[k][inside[k]][0]
    point = target.closest_point(sample[None])[0]
    return contacts + [{"link": "palm", "point": point.tolist(), "normal": target.normal(point[None])[0].tolist()}]


def hold_case(hand: HandModel, q: np.ndarray, R: np.ndarray, t: np.ndarray, contacts: list[dict], mass: float,
              mass_centre: np.ndarray) -> HoldCase:
    """The LP's view of a closed grasp: closing's contacts [{link, point, normal}] (the envelop's palm
    contact added by :func:`enveloped` if wanted) at posture q (15,) with the hand at R (3, 3), t (3,);
    the object's mass (kg) and centre of mass (3,) m."""
    points = np.array([c["point"] for c in contacts], dtype=float).reshape(-1, 3)
    normals = np.array([c["normal"] for c in contacts], dtype=float).reshape(-1, 3)
    maps = _torque_maps(hand, q, R, t, [c["link"] for c in contacts], points)
    return HoldCase(points, normals, maps, float(mass), np.asarray(mass_centre, dtype=float).reshape(3))


def _blocks(case: HoldCase, limits: np.ndarray, settings: HoldSettings):
    """One grasp's LP pieces for its six load cases: the equality matrix over [k, λ] (right-hand side
    zeros), the inequality matrix over λ (the torque limits) and its bound; λ the six blocks of cone
    coefficients."""
    edges = cone_edges(case.normals, settings.friction, settings.cone_edges)      # (C, E, 3)
    forces = edges.reshape(-1, 3).T                                               # (3, n) N per unit λ
    arms = np.repeat(case.points - case.mass_centre, settings.cone_edges, axis=0)
    wrench = np.vstack([forces, np.cross(arms, forces.T).T])                      # (6, n) about the centre of mass
    torque = np.einsum("crx,cex->rce", case.torque_maps, edges).reshape(len(limits), -1)   # (20, n)
    used = np.abs(torque).sum(axis=1) > 0          # torque rows no contact loads stay out of the LP
    torque, bound = torque[used], limits[used]
    weight = case.mass * GRAVITY
    loads = weight * (np.array([0.0, 0.0, -1.0]) + PUSHES)                        # (6, 3) N, gravity + push
    eq_k = np.concatenate([loads, np.zeros((6, 3))], axis=1).reshape(-1, 1)        # k's column: wrench + k·load = 0
    eq = sparse.hstack([sparse.csr_matrix(eq_k), sparse.block_diag([wrench] * 6)])
    ub = sparse.block_diag([np.vstack([torque, -torque])] * 6)
    return eq, ub, np.tile(np.concatenate([bound, bound]), 6)


def hold_margins(cases: list[HoldCase], settings: HoldSettings = HoldSettings()) -> np.ndarray:
    """(K,) the margins k* (object weights, module docstring) of closed grasps, solved as one LP.

    A grasp without contacts has margin 0. Raises :class:`SynthesisError` if HiGHS fails (the LP is
    always feasible and bounded, so that is a numerical failure).
    """
    margins = np.zeros(len(cases))
    live = [i for i, c in enumerate(cases) if len(c.points)]
    if not live:
        return margins
    limits = _torque_limits()
    eqs, ubs, bounds_ub, sizes = [], [], [], []
    for i in live:
        eq, ub, b = _blocks(cases[i], limits, settings)
        eqs.append(eq)
        ubs.append(sparse.hstack([sparse.csr_matrix((ub.shape[0], 1)), ub]))
        bounds_ub.append(b)
        sizes.append(eq.shape[1])
    a_eq, a_ub = sparse.block_diag(eqs, format="csr"), sparse.block_diag(ubs, format="csr")
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])    # each grasp's k is the first of its columns
    c = np.zeros(a_eq.shape[1])
    c[starts] = -1.0
    bounds = np.zeros((a_eq.shape[1], 2))
    bounds[:, 1] = np.inf
    bounds[starts, 1] = settings.max_load
    res = linprog(c, A_ub=a_ub, b_ub=np.concatenate(bounds_ub), A_eq=a_eq, b_eq=np.zeros(a_eq.shape[0]),
                  bounds=bounds, method="highs")
    if res.status != 0:
        raise SynthesisError(f"hold: the LP failed ({res.message})")
    margins[live] = np.clip(res.x[starts], 0.0, settings.max_load) + 0.0   # + 0.0: no −0.0
    return margins
