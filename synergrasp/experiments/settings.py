"""What ``synergrasp experiments paper`` runs: its settings and the paper's Table II start orientations."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from synergrasp.checks import check_fields
from synergrasp.errors import SynergraspError

FORMAT = "synergrasp.experiments/1"
#: Table II's start wrist orientations (deg, roll pitch yaw as given by the paper).
START_ORIENTATIONS = (("Santello database", (8.87, 30.0, 0.0)), ("motion analysis", (-0.48, -45.0, 0.0)))
FINGERS = ("thumb", "index", "middle", "ring", "little")


@dataclass(frozen=True)
class ExperimentSettings:
    """What the paper run does. Lengths in m, durations in s. Defaults: the full run."""

    seed: int = 0
    seeds: int = 20                                  # runs per configuration (seed, seed+1, ...): enough for stable intervals
    objects: tuple[str, ...] = ("ball", "cylinder")
    iterations: int = 1000                           # annealing iterations outside Case 5
    distances_m: tuple[float, ...] = (0.03, 0.05, 0.08)
    temperatures: tuple[str, ...] = ("eq5", "100", "vector")
    iteration_grid: tuple[int, ...] = (100, 200, 500, 1000, 2000, 5000, 10000)
    early_fraction: float = 0.2                      # "the minimum comes early": by this fraction of N ...
    early_tolerance: float = 0.01                    # ... the best Q is within this of the final
    trials: int = 3                                  # robot trials per object (Figs. 7, 9, 10)
    placement_dx_m: tuple[float, float] = (-0.05, 0.0)    # offsets from the catalogue placement
    placement_dy_m: tuple[float, float] = (-0.05, 0.05)
    reach_duration_s: float = 20.0
    # Table I literally, or the reading every earlier figure was taken on (synthesis/bounds.py)
    bounds: Literal["paper", "reconstructed"] = "reconstructed"  # the planner's bounds for every case (Case 2: against wide)
    quick: bool = False

    def __post_init__(self):
        if self.seeds < 1 or self.trials < 1:
            raise SynergraspError(f"experiments need at least 1 seed and 1 robot trial (got {self.seeds}, {self.trials})")
        check_fields(self, SynergraspError, non_negative=("early_tolerance",), positive=("reach_duration_s",),
                     fractions=("early_fraction",), intervals=("placement_dx_m", "placement_dy_m"), at_least={"iterations": 1})

    @classmethod
    def full(cls, seed: int = 0, **changes) -> "ExperimentSettings":
        return cls(seed=seed, **changes)

    @classmethod
    def reduced(cls, seed: int = 0, **changes) -> "ExperimentSettings":
        """The ``--quick`` setting: fewer seeds, a coarser iteration grid, two short robot trials."""
        return cls(**{"seed": seed, "seeds": 3, "iteration_grid": (100, 300, 1000, 3000, 10000), "trials": 2,
                      "reach_duration_s": 3.0, "quick": True, **changes})

    def run_seeds(self) -> list[int]:
        return [self.seed + i for i in range(self.seeds)]
