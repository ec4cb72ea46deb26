"""The free flight's last refine on the plant's landing prediction (a sampled objective).

The second-order expansion misses where the Coulomb friction's sign pattern moves with
mu_c (a slow joint's reversal): its optimum is then not the throw whose landings spread
least (the paper's arm at 2.2 m on the floor under 100 Nm: 10.9 mm RMS simulated at the
expansion's optimum, 5.9 mm at the prediction's). The prediction throws the plant at
fixed quadrature nodes (common to every throw, so the objective is smooth to the plant's
step), which the search cannot do itself (the plant is a layer above it): the caller
hands a `LandingPredictor` in `PlannerConfig.prediction`. Nelder-Mead needs no
gradients of it, from the expansion's optimum, in a few dozen predictions.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol

import numpy as np
from scipy.optimize import minimize

if TYPE_CHECKING:
    from throw_planner.model.arm import ArmModel
    from throw_planner.search.planner import ThrowPlan

SIMPLEX_STEP = np.array([0.02, 0.02, 0.02, 0.02])  # first simplex's edges in z [m, m, s, s]
THROW_TOLERANCE = 0.05  # of the simplex's edges: 1 mm, 1 ms
VALUE_TOLERANCE = 1e-5  # [m]


class LandingPredictor(Protocol):
    """The plant's landing prediction of a plan (`throw_sim.prediction.PlantPrediction`)."""

    def rms_error(self, arm: ArmModel, plan: ThrowPlan, objective: str,
                  torque_limits: tuple[float, ...]) -> float:
        """sqrt(E[(x_l - x_l*)^2]) [m] under the objective's theta(0) and mu_c, the plan
        made within torque_limits (the planner's: the servo's reserve left out)."""
        ...


def refine_on_samples(start: np.ndarray, value: Callable[[np.ndarray], float],
                      evaluations: int) -> tuple[np.ndarray, float, int]:
    """Nelder-Mead on value(z) (inf where infeasible) from a throw z (4,), a vertex of its
    first simplex (so no worse than it), with at most `evaluations` values: (z, its value,
    how many values)."""
    result = minimize(lambda unit: value(start + SIMPLEX_STEP * unit), np.zeros(4),
                      method="Nelder-Mead",
                      options={"maxfev": evaluations, "xatol": THROW_TOLERANCE,
                               "fatol": VALUE_TOLERANCE,
                               "initial_simplex": np.vstack([np.zeros(4), np.eye(4)])})
    return start + SIMPLEX_STEP * result.x, float(result.fun), int(result.nfev)
