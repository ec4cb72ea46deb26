"""The free flight's robustness map (not a test): every target of the map, checked.

For targets 1.5 to 8 m on the floor and 2 to 6 m at y_l = 0.5 m, under the torque
limits given (default 100, 100, 20 Nm): the free-flight plan, its peak torques, the
unperturbed landing of the nonlinear plant, and a 2000-trial batch Monte-Carlo
against the second-order prediction, for `initial_angle` (sigma 0.005, mu_c 0) and
`combined` (sigma 0.005, mu_c uniform in [0, 1]).

    .venv/bin/python bench/free_flight_map.py [T1 T2 T3]
"""

from __future__ import annotations

import dataclasses
import sys

import numpy as np

from throw_cell.params import load_config
from throw_planner.search.planner import plan_throw
from throw_planner.sensitivity.uncertainty import Uncertainty
from throw_sim.montecarlo import draw_perturbations, run_monte_carlo
from throw_sim.plant import TorqueProgram, simulate_throws

TRIALS = 2000
SIGMA = 0.005
CASES = (("initial_angle", 0.0), ("combined", (0.0, 1.0)))


def targets() -> list[tuple[float, float]]:
    return ([(float(x), 0.0) for x in np.arange(1.5, 8.01, 0.5)]
            + [(float(x), 0.5) for x in np.arange(2.0, 6.01, 0.5)])


def main(limits: tuple[float, float, float]) -> None:
    config = load_config()
    planner = dataclasses.replace(config.planner, flight="free", torque_limits=limits)
    print(f"free flight under {list(limits)} Nm, {TRIALS} trials each, sigma {SIGMA}")
    print(f"{'target':>12} {'objective':>13} {'plan s':>7} {'miss mm':>8} {'peak Nm':>18} "
          f"{'sim std':>9} {'2nd-order':>9} {'ratio':>6}")
    for x, y in targets():
        task = dataclasses.replace(config.task, landing_x=x, landing_height=y)
        for objective, friction in CASES:
            # the paper's two sources only: what this campaign perturbs
            uncertainty = Uncertainty(SIGMA, float(np.max(friction)))
            plan = plan_throw(config.arm, task, planner, uncertainty, objective)
            program = TorqueProgram.from_motion(plan.evaluation.motion)
            perturbations = draw_perturbations(TRIALS, SIGMA, friction, seed=0)
            result = run_monte_carlo(config.arm, program, perturbations, landing_height=y)
            nominal = simulate_throws(config.arm, program, np.zeros((1, 3)),
                                      landing_height=y).landing_x[0]
            _, variance = plan.expansion.moments(SIGMA, friction)
            predicted = float(np.sqrt(variance))
            peak = np.round(plan.evaluation.motion.peak_torque[0], 1).tolist()
            print(f"{x:5.1f}, {y:3.1f} m {objective:>13} {plan.planning_time:7.1f} "
                  f"{(nominal - x) * 1e3:8.2f} {peak!s:>18} {result.landing_std:9.5f} "
                  f"{predicted:9.5f} {result.landing_std / predicted:6.3f}", flush=True)


if __name__ == "__main__":
    main(tuple(float(v) for v in sys.argv[1:4]) if len(sys.argv) > 3 else (100.0, 100.0, 20.0))
