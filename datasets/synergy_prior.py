"""The tracker's shipped synergy prior, built from the project's own generated grasps.

Every grasp type on every catalogue object (:func:`synergrasp.datasets.grasptypes.grasp_target`),
hands drawn from the tuning seeds, postures along each closing path: a generic prior that uses no
recorded or published set. :class:`synergrasp.estimation.synergy_prior.SynergyPrior` is the model
and reads the shipped file; the generator, which may import every stage, builds it.
``python -m synergrasp.datasets.synergy_prior`` rebuilds estimation's ``data/synergy_prior.json``.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import numpy as np

from synergrasp.datasets.grasptypes import GRASP_TYPES, grasp_target
from synergrasp.datasets.handskin import HandSkin
from synergrasp.datasets.variation import TUNING_SEEDS, draw_hand
from synergrasp.estimation.synergy_prior import SynergyPrior
from synergrasp.synthesis.objects import CATALOGUE

SOURCE = "synergrasp generated grasps (tuning seeds)"


def _generated_postures(hands: int = 6, steps: int = 4) -> np.ndarray:
    """Postures (N, 17) rad of the project's generated grasps: every grasp type on every catalogue
    object with ``hands`` hands of the tuning seeds, at ``steps`` points from the preshape to the
    grasp (the closing a tracker sees)."""
    out = []
    for seed in TUNING_SEEDS[:hands]:
        shape = draw_hand(seed)
        geometry = shape.geometry()
        skin_dims = HandSkin(marker_radius=0.5 * shape.marker_diameter_m).scaled(shape.scale)
        rng = np.random.default_rng(seed)
        for grasp in GRASP_TYPES:
            for obj in CATALOGUE:
                g = grasp_target(grasp, obj, geometry, skin_dims, rng)
                for f in np.linspace(0.0, 1.0, steps):
                    out.append(g.preshape + f * (g.posture - g.preshape))
    return np.array(out)


def build_prior() -> SynergyPrior:
    """The shipped prior: probabilistic PCA of :func:`_generated_postures`."""
    return SynergyPrior.from_postures(_generated_postures(), source=SOURCE)


def main() -> None:
    """Rebuild the shipped prior file (estimation's package data)."""
    path = Path(str(resources.files("synergrasp.estimation").joinpath("data/synergy_prior.json")))
    path.parent.mkdir(exist_ok=True)
    path.write_text(json.dumps(build_prior().to_dict()) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
