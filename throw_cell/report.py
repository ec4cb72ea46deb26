"""The demo's report: figures (matplotlib) and report.md from plain data, no ROS.

Every input is a dict of plain numbers and lists, as the demo collected them from the
suite; every figure is a PNG in the run folder, referenced from report.md.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from throw_cell.robustness_map import check_points
from throw_sim.plant import ballistic_landing, flight_path

PAPER = {
    "table2": {"optimal": {"release_x": 0.264, "release_y": 0.912, "release_time": 0.132,
                           "index": 36.1},
               "non_optimal": {"release_x": 0.180, "release_y": 0.431, "release_time": 0.090,
                               "index": 139.2}},
    "table3": {"optimal": {"release_x": 0.284, "release_y": 1.023, "release_time": 0.142,
                           "index": 3.32e-3},
               "non_optimal": {"release_x": 0.330, "release_y": 1.277, "release_time": 0.165,
                               "index": 0.635}},
    "fig8": {"optimal_variance": 0.030, "non_optimal_variance": 0.474, "std_ratio": 0.252,
             "index_ratio": 0.259},
    "fig10": {"optimal_shift": 0.040, "non_optimal_shift": -0.548},
}
STYLE = {"figure.dpi": 110, "font.size": 10, "axes.grid": True, "grid.alpha": 0.3}


def save(fig, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def labels(ax, xlabel: str, ylabel: str, title: str) -> None:
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8)


def arm_points(lengths: list[float], theta: np.ndarray) -> np.ndarray:
    """Base, elbow, wrist and tip positions (4, 2) of joint angles theta (3,)."""
    alpha = np.cumsum(theta)
    steps = np.asarray(lengths)[:, None] * np.stack([np.cos(alpha), np.sin(alpha)], axis=1)
    return np.vstack([[0.0, 0.0], np.cumsum(steps, axis=0)])


def flight(release: dict, gravity: float, count: int = 60) -> np.ndarray:
    position = np.array(release["position"])
    velocity = np.array(release["velocity"])
    flight_time, _ = ballistic_landing(position, velocity, gravity)
    return flight_path(position, velocity, gravity, np.linspace(0, float(flight_time), count))


def figure_sensitivity(sweep: dict, marks: dict, path: Path, key: str, ylabel: str,
                       title: str, log: bool) -> None:
    x = np.array(sweep["release_x"])
    y = np.array(sweep[key])
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(6.4, 4.0))
        ax.plot(x, np.abs(y) if log else y, color="tab:blue", label=ylabel)
        for name, (value, color) in marks.items():
            ax.axvline(value, color=color, linestyle="--", label=f"{name}: x_r = {value:.3f} m")
        if log:
            ax.set_yscale("log")
        ax.set_xlabel("release x_r [m]")
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.legend(loc="best", fontsize=8)
        save(fig, path)


def figure_arm_motion(motions: dict, lengths: list[float], gravity: float, path: Path) -> None:
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(1, len(motions), figsize=(5.2 * len(motions), 4.6),
                                 sharey=True)
        for ax, (name, motion) in zip(np.atleast_1d(axes), motions.items(), strict=True):
            positions = np.array(motion["positions"])
            frames = np.linspace(0, len(positions) - 1, 8).astype(int)
            for k, frame in enumerate(frames):
                points = arm_points(lengths, positions[frame])
                last = k == len(frames) - 1
                ax.plot(points[:, 0], points[:, 1], "-o", ms=3, lw=2 if last else 1,
                        color="tab:red" if last else ("black" if k == 0 else "0.6"))
            tips = np.array([arm_points(lengths, p)[-1] for p in positions])
            ax.plot(tips[:, 0], tips[:, 1], color="tab:blue", label="end-effector")
            path_xy = flight(motion["release"], gravity)
            ax.plot(path_xy[:, 0], path_xy[:, 1], "--", color="tab:red", label="ball")
            ax.set_xlim(-1.2, 1.6)
            ax.set_ylim(-1.0, 2.6)
            ax.set_aspect("equal")
            ax.set_xlabel("x [m]")
            ax.set_title(f"{name} (t_r = {motion['release']['time']:.3f} s)")
        np.atleast_1d(axes)[0].set_ylabel("y [m]")
        np.atleast_1d(axes)[0].legend(loc="upper left", fontsize=8)
        fig.suptitle("Throwing motion: start (black), transitions (grey), release (red)")
        save(fig, path)


def figure_torques(motion: dict, path: Path) -> None:
    time = np.array(motion["time"])
    effort = np.array(motion["effort"])
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(6.4, 3.8))
        braking = motion.get("follow_through", {"time": [], "effort": []})
        braking_time, braking_effort = np.array(braking["time"]), np.array(braking["effort"])
        for j in range(3):
            line, = ax.plot(time * 1e3, effort[:, j], label=f"joint {j + 1}")
            if braking_time.size:
                ax.plot(braking_time * 1e3, braking_effort[:, j], ":", color=line.get_color())
        if braking_time.size:
            ax.axvline(motion["release"]["time"] * 1e3, color="0.5", lw=0.8)
        labels(ax, "time [ms]", "feed-forward torque [Nm]", "Torques of the optimal throw "
               f"(x_r = {motion['release']['position'][0]:.3f} m; dotted: follow-through)")
        save(fig, path)


def figure_histograms(campaigns: dict, target: float, path: Path) -> None:
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(6.4, 4.0))
        landings = np.concatenate([np.array(c["landings"]) for c in campaigns.values()])
        bins = np.linspace(np.nanmin(landings), np.nanmax(landings), 60)
        for (name, campaign), color in zip(campaigns.items(), ("tab:red", "tab:blue"),
                                           strict=False):
            values = np.array(campaign["landings"])
            ax.hist(values[np.isfinite(values)], bins=bins, alpha=0.6, color=color,
                    label=f"{name}: mean {campaign['landing_mean']:.3f} m, variance "
                          f"{campaign['landing_std'] ** 2:.3f} m²")
        ax.axvline(target, color="black", lw=1, label=f"target x_l = {target} m")
        labels(ax, "landing x_l [m]", "trials",
               "Landing points with perturbed initial joint angles")
        save(fig, path)


def figure_loci(campaigns: dict, gravity: float, path: Path, count: int = 100) -> None:
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(1, len(campaigns), figsize=(5.6 * len(campaigns), 4.0),
                                 sharey=True)
        for ax, (name, campaign) in zip(np.atleast_1d(axes), campaigns.items(), strict=True):
            for row in campaign["trials"][:count]:
                xy = flight({"position": row["release_position"],
                             "velocity": row["release_velocity"]}, gravity)
                ax.plot(xy[:, 0], xy[:, 1], lw=0.5, color="tab:red", alpha=0.5)
            ax.set_title(f"{name}: first {min(count, len(campaign['trials']))} trials")
            ax.set_xlabel("x [m]")
        np.atleast_1d(axes)[0].set_ylabel("y [m]")
        fig.suptitle("Flight loci with perturbed initial joint angles")
        save(fig, path)


def figure_friction(friction: dict, gravity: float, path: Path) -> None:
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(1, 2, figsize=(11.5, 4.0))
        cmap = plt.get_cmap("viridis")
        for name, throws in friction.items():
            for throw in throws:
                xy = flight(throw["release"], gravity)
                axes[0].plot(xy[:, 0], xy[:, 1], lw=0.8,
                             color=cmap(throw["coulomb_friction"]),
                             linestyle="-" if name.startswith("optimal") else "--")
            mu = [t["coulomb_friction"] for t in throws]
            axes[1].plot(mu, [t["landing_x"] for t in throws], "o-", label=name)
        axes[0].set_xlabel("x [m]")
        axes[0].set_ylabel("y [m]")
        axes[0].set_title("Loci for mu_c = 0 ... 1 (colour), optimal solid")
        axes[1].set_xlabel("Coulomb friction mu_c [Nm]")
        axes[1].set_ylabel("landing x_l [m]")
        axes[1].set_title("Landing point against Coulomb friction")
        axes[1].legend(fontsize=8)
        save(fig, path)


def figure_combined(campaign: dict, path: Path) -> None:
    values = np.array(campaign["landings"])
    values = values[np.isfinite(values)]
    mean, std = campaign["predicted_landing_mean"], campaign["predicted_landing_std"]
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(6.4, 4.0))
        ax.hist(values, bins=50, density=True, alpha=0.6, color="tab:purple",
                label=f"simulated: mean {campaign['landing_mean']:.3f} m, std "
                      f"{campaign['landing_std']:.3f} m")
        x = np.linspace(values.min(), values.max(), 200)
        ax.plot(x, np.exp(-0.5 * ((x - mean) / std) ** 2) / (std * np.sqrt(2 * np.pi)),
                color="black", label=f"linearized: mean {mean:.3f} m, std {std:.3f} m")
        labels(ax, "landing x_l [m]", "density [1/m]",
               "Combined objective: both uncertainties at once")
        save(fig, path)


def figure_beyond(paper: dict, free: dict, target: float, path: Path) -> None:
    """The paper's optimum and the free-flight plan at the same target and perturbation:
    both on the paper's scale, then the free flight's own."""
    misses = {name: (np.array(c["landings"]) - target) * 1e3 for name, c in
              (("paper's optimum", paper), ("free flight", free))}
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(1, 2, figsize=(10.0, 3.8))
        for ax, names in zip(axes, (list(misses), ["free flight"]), strict=True):
            for name, color in zip(misses, ("tab:red", "tab:blue"), strict=True):
                if name in names:
                    values = misses[name][np.isfinite(misses[name])]
                    ax.hist(values, bins=60, alpha=0.6, color=color,
                            label=f"{name}: std {np.std(values, ddof=1):.2f} mm")
            labels(ax, "landing - target [mm]", "trials", "" if len(names) == 1 else
                   "Same target, same sigma: the planner chooses the flight")
            ax.legend(fontsize=8)
        axes[1].set_title("the free flight alone", fontsize=10)
        save(fig, path)


def figure_robustness_map(robustness: dict, path: Path) -> None:
    """Predicted landing std over the targets per torque limit and row, the batch
    Monte-Carlo as markers, the paper's fixed flight as a reference; plan times beside."""
    points = [p for p in robustness["points"] if "predicted_std" in p]
    colors = dict(zip(sorted({p["torque_limit"] for p in points}),
                      ("tab:orange", "tab:blue", "tab:green", "tab:purple"), strict=False))
    with plt.rc_context(STYLE):
        fig, (ax, times) = plt.subplots(1, 2, figsize=(11.0, 4.0),
                                        gridspec_kw={"width_ratios": [3, 2]})
        for limit, color in colors.items():
            for height, style, marker in ((0.0, "-", "o"), (0.5, "--", "s")):
                row = sorted((p for p in points if p["torque_limit"] == limit
                              and p["landing_height"] == height), key=lambda p: p["landing_x"])
                if not row:
                    continue
                x = [p["landing_x"] for p in row]
                name = f"{limit:g} Nm, y_l = {height:g} m"
                ax.plot(x, [p["predicted_std"] * 1e3 for p in row], style, color=color,
                        label=f"{name}: predicted")
                ax.plot(x, [p["simulated_std"] * 1e3 for p in row], marker, color=color,
                        fillstyle="none", label=f"{name}: simulated")
                times.plot(x, [p["planning_time"] for p in row], style + marker, color=color,
                           label=name)
        paper = robustness["paper"]
        ax.plot([paper["landing_x"]], [paper["simulated_std"] * 1e3], "*", color="tab:red",
                markersize=12, label="paper's fixed flight (simulated)")
        ax.set_yscale("log")
        labels(ax, "target x_l [m]", "landing std [mm]",
               f"Free flight, combined: sigma {robustness['sigma']} rad, mu_c in [0, 1] Nm")
        ax.legend(fontsize=6, ncol=2)
        labels(times, "target x_l [m]", "cold plan time [s]", "Planning time of each point")
        times.legend(fontsize=6)
        save(fig, path)


def figure_real_arms(arms: dict, path: Path) -> None:
    """Each robot's planned motions (joint axes and tool, motion and follow-through) over
    its floor, with the ball's release velocity."""
    robots = arms["robots"]
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(1, len(robots), figsize=(5.0 * len(robots), 4.2))
        for ax, (robot, data) in zip(np.atleast_1d(axes), robots.items(), strict=True):
            motions = [m for m in data["motions"] if m["landing_height"] == 0.0]
            for motion, color in zip(motions, plt.cm.viridis(np.linspace(0, 0.9,
                                                                         len(motions))),
                                     strict=True):
                for frame in np.array(motion["points"]):  # (4, 2) per drawn sample
                    ax.plot(frame[:, 0], frame[:, 1], color=color, alpha=0.35, lw=1)
                ax.annotate("", xy=np.add(motion["release"], np.multiply(motion["velocity"],
                                                                         0.08)),
                            xytext=motion["release"],
                            arrowprops={"arrowstyle": "->", "color": color})
                ax.plot([], [], color=color, label=f"x_l = {motion['landing_x']:g} m")
            ax.axhline(data["floor"], color="0.3", lw=2)
            ax.set_aspect("equal")
            labels(ax, "x [m]", "z [m]", f"{robot}: throws over the floor")
            ax.legend(fontsize=7)
        save(fig, path)


def figure_calibration(calibration: dict, path: Path) -> None:
    """Identified against true parameters (each as its identified minus true value over
    its std: the 95% interval is +-1.96) and the landings before and after re-planning."""
    rows = calibration["parameters"]
    with plt.rc_context(STYLE):
        fig, (left, right) = plt.subplots(1, 2, figsize=(12.0, 4.4))
        z = [(r["value"] - r["truth"]) / r["std"] for r in rows]
        left.errorbar(range(len(rows)), z, yerr=1.96, fmt="o", color="tab:blue", capsize=3,
                      label="identified, 95% interval (in stds)")
        left.axhline(0.0, color="black", lw=1, label="true arm")
        left.set_xticks(range(len(rows)), [r["name"] for r in rows], rotation=70, fontsize=7)
        labels(left, "", "(identified - true) / std",
               f"Identified against true (seed {calibration['seed']})")
        left.legend(fontsize=8)
        for name, color in (("before", "tab:red"), ("after", "tab:green")):
            campaign = calibration[name]
            values = np.array(campaign["landings"])
            right.hist(values[np.isfinite(values)], bins=30, alpha=0.6, color=color,
                       label=f"{name}: mean {campaign['landing_mean']:.4f} m, std "
                             f"{campaign['landing_std'] * 1e3:.2f} mm")
        right.axvline(calibration["target"], color="black", lw=1, label="target")
        labels(right, "landing x_l [m]", "trials", "The true arm's landings")
        right.legend(fontsize=8)
        save(fig, path)


def calibration_summary(calibration: dict) -> dict:
    """The calibration's numbers: bias and std before and after, intervals holding the
    truth."""
    rows = calibration["parameters"]

    def numbers(campaign: dict) -> dict:
        return {"landing_mean": campaign["landing_mean"], "landing_std": campaign["landing_std"],
                "bias": campaign["landing_mean"] - calibration["target"],
                "trials_done": campaign["trials_done"]}

    return {"seed": calibration["seed"], "bag": calibration["bag"],
            "throws": calibration["throws"], "samples": calibration["samples"],
            "one_way": calibration["one_way"], "parameters": rows,
            "intervals_holding_the_truth": sum(r["low"] <= r["truth"] <= r["high"]
                                               for r in rows),
            "before": numbers(calibration["before"]), "after": numbers(calibration["after"]),
            "budget_std": {name: b["landing_std"] for name, b in calibration["budgets"].items()}}


def calibration_lines(c: dict) -> list[str]:
    before, after = c["before"], c["after"]
    lines = ["## Calibration: the cell learns its arm", "",
             f"A true arm drawn at three times the default stds (seed {c['seed']}: plant.* "
             "on the simulators; the planner does not know it). Its throws were recorded "
             f"({c['throws']} throws, {c['samples']} samples: excitations and the planner's "
             "own throws) into `" + c["bag"] + "`, identified by the Monte-Carlo node's "
             "`identify` action and set on the planner (Figures `calibration.png`, "
             "`calibration_budgets.png`).", "",
             "| | mean landing error [mm] | std [mm] | trials |", "| --- | --- | --- | --- |",
             f"| nominal plan | {before['bias'] * 1e3:+.2f} | {before['landing_std'] * 1e3:.2f} "
             f"| {before['trials_done']} |",
             f"| re-planned on the identified arm | {after['bias'] * 1e3:+.2f} | "
             f"{after['landing_std'] * 1e3:.2f} | {after['trials_done']} |", "",
             f"{c['intervals_holding_the_truth']} of {len(c['parameters'])} 95% intervals hold "
             "the true value (in units of joint 1's actuator)."
             + (f" Not in the data: {', '.join(c['one_way'])}." if c["one_way"] else ""), "",
             "| parameter | identified | 95% interval | true |", "| --- | --- | --- | --- |"]
    lines += [f"| {r['name']} | {r['value']:.6g} | [{r['low']:.6g}, {r['high']:.6g}] | "
              f"{r['truth']:.6g} |" for r in c["parameters"]]
    lines += ["", "Predicted landing std over every source of the budget: "
              + "; ".join(f"{name} {std * 1e3:.2f} mm" for name, std in c["budget_std"].items())
              + ".", ""]
    return lines


def source_kind(source: str) -> str:
    """initial_angle_2 -> initial_angle; payload_mass -> payload_mass."""
    kind, _, joint = source.rpartition("_")
    return kind if joint.isdigit() else source


def budget_by_kind(rows: list[dict]) -> dict[str, float]:
    """The mean square landing error of each kind of source (joints summed; a shift's
    square) [m^2]."""
    squares: dict[str, float] = {}
    for r in rows:
        squares[source_kind(r["source"])] = squares.get(source_kind(r["source"]), 0.0) + (
            r["variance"] + r.get("shift", 0.0) ** 2)
    return squares


def figure_budgets(budgets: dict, path: Path) -> None:
    """Stacked bars: each plan's predicted mean square error by kind of source."""
    kinds = list(budget_by_kind(next(iter(budgets.values()))["rows"]))
    colors = plt.get_cmap("tab10")(np.arange(len(kinds)))
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(7.6, 4.8))
        for k, budget in enumerate(budgets.values()):
            squares = budget_by_kind(budget["rows"])
            total = sum(squares.values())
            left = 0.0
            for kind, color in zip(kinds, colors, strict=True):
                share = squares[kind] / max(total, 1e-300)
                ax.barh(k, share, left=left, color=color, label=kind if k == 0 else None)
                left += share
            ax.text(1.01, k, f"rms {np.sqrt(total):.3f} m", va="center", fontsize=8)
        ax.set_yticks(range(len(budgets)), list(budgets), fontsize=8)
        ax.set_xlim(0, 1.25)
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=5)
        labels(ax, "share of the predicted landing variance", "",
               "Uncertainty budgets: every model source")
        save(fig, path)


def row(name: str, paper: float, ours: float, digits: int = 3) -> str:
    diff = ours - paper
    relative = f" ({diff / paper:+.1%})" if paper else ""
    return f"| {name} | {paper:.{digits}f} | {ours:.{digits}f} | {diff:+.{digits}f}{relative} |"


def write_report(out: Path, data: dict) -> list[str]:
    """All figures, summary.json and report.md; the figure file names."""
    gravity, target = data["gravity"], data["target"]
    plans = data["plans"]
    sweep = plans["initial_angle"]["sweep"]
    figures = {
        "fig5_arm_motion.png": lambda p: figure_arm_motion(
            {f"x_r = {k}": plans[f"fixed_{k}"] for k in ("0.20", "0.40")},
            data["link_lengths"], gravity, p),
        "fig6_initial_angle_index.png": lambda p: figure_sensitivity(
            sweep, {"optimal": (0.264, "tab:red"), "non-optimal": (0.180, "tab:green")}, p,
            "initial_angle_index", "I_init = |d x_l / d theta(0)| [m/rad]",
            "Sensitivity to the initial joint angles (eq. 57)", log=True),
        "fig7_coulomb_sensitivity.png": lambda p: figure_sensitivity(
            sweep, {"optimal": (0.284, "tab:red"), "non-optimal": (0.330, "tab:green")}, p,
            "coulomb_sensitivity", "I_Co = |d x_l / d mu_c| [m/Nm]",
            "Sensitivity to Coulomb friction (eq. 58)", log=True),
        "fig8_landing_histograms.png": lambda p: figure_histograms(
            {"optimal": data["campaigns"]["optimal"],
             "non-optimal": data["campaigns"]["non_optimal"]}, target, p),
        "fig9_flight_loci.png": lambda p: figure_loci(
            {"optimal": data["campaigns"]["optimal"],
             "non-optimal": data["campaigns"]["non_optimal"]}, gravity, p),
        "fig10_coulomb_loci.png": lambda p: figure_friction(data["friction"], gravity, p),
        "torques_optimal.png": lambda p: figure_torques(plans["fixed_0.264"], p),
        "combined_objective.png": lambda p: figure_combined(data["campaigns"]["combined"], p),
        "uncertainty_budgets.png": lambda p: figure_budgets(data["model"]["budgets"], p),
        "beyond_the_paper.png": lambda p: figure_beyond(
            data["campaigns"]["optimal"], data["campaigns"]["free_flight"], target, p),
        "robustness_map.png": lambda p: figure_robustness_map(data["robustness"], p),
        "real_arms.png": lambda p: figure_real_arms(data["real_arms"], p),
        "calibration.png": lambda p: figure_calibration(data["calibration"], p),
        "calibration_budgets.png": lambda p: figure_budgets(data["calibration"]["budgets"], p),
    }
    for name, draw in figures.items():
        draw(out / name)
    summary = summarize(data)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    (out / "report.md").write_text(markdown(summary, list(figures)))
    return list(figures)


def summarize(data: dict) -> dict:
    plans, campaigns = data["plans"], data["campaigns"]

    def motion(name: str, index_key: str) -> dict:
        plan = plans[name]
        return {"release_x": plan["release"]["position"][0],
                "release_y": plan["release"]["position"][1],
                "release_time": plan["release"]["time"], "index": plan[index_key]}

    optimal, non_optimal = campaigns["optimal"], campaigns["non_optimal"]
    shifts = {name: throws[-1]["landing_x"] - throws[0]["landing_x"]
              for name, throws in data["friction"].items()}

    def campaign_numbers(c: dict) -> dict:
        return {key: c[key] for key in ("release_x", "trials_done", "landing_mean",
                                        "landing_std", "predicted_landing_mean",
                                        "predicted_landing_std", "bag_path", "output_dir")}

    return {
        "table2": {"optimal": motion("fixed_0.264", "initial_angle_index"),
                   "non_optimal": motion("fixed_0.180", "initial_angle_index")},
        "table3": {"optimal": motion("fixed_0.284", "coulomb_index"),
                   "non_optimal": motion("fixed_0.330", "coulomb_index")},
        "optima": {name: plans[name]["release"]["position"][0]
                   for name in ("initial_angle", "coulomb", "combined")},
        "fig8": {"optimal_variance": optimal["landing_std"] ** 2,
                 "non_optimal_variance": non_optimal["landing_std"] ** 2,
                 "std_ratio": optimal["landing_std"] / non_optimal["landing_std"],
                 "index_ratio": (plans["fixed_0.264"]["initial_angle_index"]
                                 / plans["fixed_0.180"]["initial_angle_index"])},
        "fig10": {"optimal_shift": shifts["optimal (x_r = 0.284)"],
                  "non_optimal_shift": shifts["non-optimal (x_r = 0.330)"]},
        "campaigns": {name: campaign_numbers(c) for name, c in campaigns.items()},
        "trials": data["trials"],
        "model": model_summary(data["model"], campaigns["every_source"]),
        "beyond": beyond_summary(plans["fixed_0.264"], plans["free_flight"],
                                 campaigns["optimal"], campaigns["free_flight"]),
        "robustness_map": {**data["robustness"],
                           "simulated_over_predicted": _range(check_points(
                               data["robustness"]["points"]))},
        "real_arms": {**data["real_arms"], "floor_cost": data["floor_cost"]},
        "calibration": calibration_summary(data["calibration"]),
    }


def _range(values: np.ndarray) -> list[float]:
    return [float(np.min(values)), float(np.max(values))] if len(values) else []


def beyond_summary(paper_plan: dict, free_plan: dict, paper: dict, free: dict) -> dict:
    """The paper's optimum against the free-flight plan, as planned and as thrown."""
    def numbers(plan: dict, campaign: dict) -> dict:
        return {"release": plan["release"], "flight": plan["flight"],
                "peak_torque": plan["peak_torque"], "planning_time": plan["planning_time"],
                "initial_angle_index": plan["initial_angle_index"],
                **{key: campaign[key] for key in (
                    "trials_done", "landing_mean", "landing_std", "landing_std_low",
                    "landing_std_high", "predicted_landing_std", "second_order_landing_std")}}

    result = {"paper_optimum": numbers(paper_plan, paper),
              "free_flight": numbers(free_plan, free)}
    result["std_ratio"] = paper["landing_std"] / free["landing_std"]
    return result


def model_summary(model: dict, through_simulators: dict) -> dict:
    """The model-uncertainty section: budgets, differences, campaigns with intervals."""
    keys = ("release_x", "landing_std", "landing_std_low", "landing_std_high",
            "predicted_landing_std", "predicted_std_inside")
    campaigns = {"paper optimum (through the simulators)":
                 {key: through_simulators[key] for key in keys}}
    campaigns.update({f"{name} (in-process)": {key: c[key] for key in keys}
                      for name, c in model["campaigns"].items()})
    return {"stds": model["stds"], "torque_limits": model["torque_limits"],
            "budgets": {name: {"release_x": b["release_x"], "landing_std": b["landing_std"],
                               "peak_torque": b["peak_torque"],
                               "variance_by_kind": budget_by_kind(b["rows"])}
                        for name, b in model["budgets"].items()},
            "differences": model["differences"], "campaigns": campaigns}


def beyond_lines(b: dict) -> list[str]:
    """Beyond the paper: the same target and perturbation, the flight chosen by the planner."""
    lines = ["## Beyond the paper: the planner chooses the flight", "",
             "The paper's optimum (its parabola, no torque limits) against the free-flight "
             "`initial_angle` plan within the torque limits, both thrown through the "
             "simulators with sigma = 0.005 rad:", "",
             "| plan | release (x, y) [m] | t_r [s] | peak torques [Nm] | planned in [s] "
             "| predicted std [mm] (second order) | simulated std [mm] (95%) |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for name, n in (("paper's optimum", b["paper_optimum"]), ("free flight", b["free_flight"])):
        position = n["release"]["position"]
        lines.append(
            f"| {name} | ({position[0]:.3f}, {position[1]:.3f}) | {n['release']['time']:.3f} | "
            f"{', '.join(f'{t:.0f}' for t in n['peak_torque'])} | {n['planning_time']:.2f} | "
            f"{n['predicted_landing_std'] * 1e3:.2f} ({n['second_order_landing_std'] * 1e3:.2f})"
            f" | {n['landing_std'] * 1e3:.2f} ({n['landing_std_low'] * 1e3:.2f} - "
            f"{n['landing_std_high'] * 1e3:.2f}) |")
    return [*lines, "", f"The free flight lands {b['std_ratio']:.0f} times more tightly "
            "(Figure `beyond_the_paper.png`).", ""]


def robustness_lines(r: dict) -> list[str]:
    """The robustness map: every target, torque limit and row, planned and thrown."""
    paper = r["paper"]
    ratios = r["simulated_over_predicted"]
    lines = ["### The robustness map", "",
             f"Free-flight `combined` plans (sigma = {r['sigma']} rad, mu_c uniform in "
             f"[0, 1] Nm) per torque limit (joints 1, 2; joint 3 at a fifth), each thrown "
             f"{r['trials']} times in a batch Monte-Carlo (Figure `robustness_map.png`). "
             f"The paper's fixed flight at {paper['landing_x']:g} m under the same "
             f"perturbation: predicted {paper['predicted_std'] * 1e3:.1f} mm, simulated "
             f"{paper['simulated_std'] * 1e3:.1f} mm.", ""]
    if ratios:
        lines += [f"Simulated over predicted std: {ratios[0]:.3f} to {ratios[1]:.3f}.", ""]
    lines += ["| torque limits [Nm] | target (x_l, y_l) [m] | planned in [s] | predicted std "
              "[mm] | simulated std [mm] (95%) | peak torques [Nm] |",
              "| --- | --- | --- | --- | --- | --- |"]
    for p in r["points"]:
        limits = ", ".join(f"{t:g}" for t in p["torque_limits"])
        target = f"({p['landing_x']:g}, {p['landing_height']:g})"
        if "reason" in p:
            lines.append(f"| {limits} | {target} | {p['planning_time']:.2f} | no plan: "
                         f"{p['reason']} | | |")
            continue
        lines.append(
            f"| {limits} | {target} | {p['planning_time']:.2f} | {p['predicted_std'] * 1e3:.2f} "
            f"| {p['simulated_std'] * 1e3:.2f} ({p['std_low'] * 1e3:.2f} - "
            f"{p['std_high'] * 1e3:.2f}) | {', '.join(f'{t:.0f}' for t in p['peak_torque'])} |")
    return [*lines, ""]


def model_lines(m: dict, trials: int) -> list[str]:
    """Beyond the paper: every model source, its budget, its check against the plant."""
    stds = ", ".join(f"{source} {std:g}" for source, std in m["stds"].items() if std > 0)
    lines = ["## Every model uncertainty (beyond the paper)", "",
             f"Stds of the user's `uncertainty.*` parameters: {stds} (SI units; mu_c is the "
             "Coulomb term's magnitude, eq. 59). Free flights within "
             f"{m['torque_limits']} Nm.", "",
             "| plan | x_r [m] | predicted std [m] | largest sources | peak torques [Nm] |",
             "| --- | --- | --- | --- | --- |"]
    for name, b in m["budgets"].items():
        total = sum(b["variance_by_kind"].values()) or 1.0
        largest = sorted(b["variance_by_kind"].items(), key=lambda item: -item[1])[:3]
        lines.append(f"| {name} | {b['release_x']:.3f} | {b['landing_std']:.4f} | "
                     + ", ".join(f"{kind} {v / total:.0%}" for kind, v in largest)
                     + f" | {', '.join(f'{t:.0f}' for t in b['peak_torque'])} |")
    lines += ["", "Sensitivities at the paper's optimum: the linearized model (adjoint sweep) "
              "against central differences of the nonlinear plant:", "",
              "| source | linearized d x_l/dp | plant | relative difference |",
              "| --- | --- | --- | --- |"]
    for d in m["differences"]:
        relative = (d["linearized"] - d["plant"]) / d["plant"] if d["plant"] else 0.0
        lines.append(f"| {d['source']} | {d['linearized']:+.4g} | {d['plant']:+.4g} | "
                     f"{relative:+.2%} |")
    lines += ["", f"Campaigns of {trials} trials with every source with a std perturbed "
              "(Coulomb friction 0; 95% interval of the simulated std, chi-square):", "",
              "| campaign | x_r [m] | simulated std [m] | 95% interval [m] | predicted [m] "
              "| inside |", "| --- | --- | --- | --- | --- | --- |"]
    for name, c in m["campaigns"].items():
        lines.append(f"| {name} | {c['release_x']:.3f} | {c['landing_std']:.4f} | "
                     f"{c['landing_std_low']:.4f} - {c['landing_std_high']:.4f} | "
                     f"{c['predicted_landing_std']:.4f} | "
                     f"{'yes' if c['predicted_std_inside'] else 'no'} |")
    return [*lines, ""]


def real_arms_lines(a: dict) -> list[str]:
    """The UR5 and the Panda from their URDFs, and what the floor costs the paper's arm."""
    lines = ["## Real arms", "",
             "Free-flight plans of `config/ur5.yaml` and `config/panda.yaml` (their URDFs "
             "through Pinocchio, their limits, the floor), each thrown "
             f"{a['trials']} times in a batch Monte-Carlo (Figure `real_arms.png`). Peaks are "
             "over the motion and the follow-through, as fractions of the URDF's limits.", ""]
    for robot, data in a["robots"].items():
        lines += [f"### {robot} ({', '.join(data['joints'])})", "",
                  f"sigma = {data['sigma']} rad per joint, mu_c uniform in [0, "
                  f"{data['coulomb_friction']:g}] Nm (the config's uncertainty.*).", "",
                  "| target (x_l, y_l) [m] | planned in [s] | predicted std [mm] (second "
                  "order) | simulated std [mm] (95%) | peak speed / limit | peak torque / "
                  "limit |",
                  "| --- | --- | --- | --- | --- | --- |"]
        for p in data["points"]:
            target = f"({p['landing_x']:g}, {p['landing_height']:g})"
            if "reason" in p:
                lines.append(f"| {target} | | no plan; binding: {p['binding']} | | | |")
                continue
            lines.append(
                f"| {target} | {p['planning_time']:.2f} | {p['predicted_std'] * 1e3:.2f} "
                f"({p['second_order_std'] * 1e3:.2f}) | "
                f"{p['simulated_std'] * 1e3:.2f} ({p['std_low'] * 1e3:.2f} - "
                f"{p['std_high'] * 1e3:.2f}) | "
                f"{', '.join(f'{v:.2f}' for v in p['speed_fraction'])} | "
                f"{', '.join(f'{v:.2f}' for v in p['torque_fraction'])} |")
        lines.append("")
    lines += ["### What the floor costs the paper's arm", "",
              "Free-flight `initial_angle` plans of the shipped config with the floor at "
              "y = 0 (the arm's base on it) and without it.", "",
              "| target x_l [m] | I_init with the floor | without | second-order std of "
              "theta(0) with the floor [mm] | without [mm] |", "| --- | --- | --- | --- | --- |"]
    for row in a["floor_cost"]:
        cells = []
        for key, scale, digits in (("initial_angle_index", 1.0, 4),
                                   ("second_order_std", 1e3, 1)):
            for name in ("floor", "no_floor"):
                value = row[name].get(key)
                cells.append("no plan" if value is None else f"{value * scale:.{digits}f}")
        lines.append(f"| {row['landing_x']:g} | {cells[0]} | {cells[1]} | {cells[2]} | "
                     f"{cells[3]} |")
    return [*lines, ""]


def motion_rows(paper: dict, ours: dict, index_label: str, index_digits: int) -> list[str]:
    """Rows of Table II or III: x_r, y_r, t_r and the index of both motions."""
    lines = []
    for key, label in (("optimal", "optimal"), ("non_optimal", "non-optimal")):
        for field, name, digits in (("release_x", "x_r [m]", 3), ("release_y", "y_r [m]", 3),
                                    ("release_time", "t_r [s]", 3),
                                    ("index", index_label, index_digits)):
            lines.append(row(f"{label} {name}", paper[key][field], ours[key][field], digits))
    return lines


def markdown(s: dict, figures: list[str]) -> str:
    p = PAPER
    t2, t3 = s["table2"], s["table3"]
    lines = [
        "# throw_cell: the paper's experiment through the cell", "",
        "Planned with `plan_throw`, thrown by the simulator nodes over ROS 2 "
        f"({s['trials']} trials per campaign), recorded as rosbag2 bags.", "",
        "## Table II: perturbation of the initial joint angles", "",
        "| quantity | paper | throw_cell | difference |", "| --- | --- | --- | --- |",
    ]
    lines += motion_rows(p["table2"], t2, "I_init", 1)
    lines += [row("throw_cell's own optimum x_r [m]", p["table2"]["optimal"]["release_x"],
                  s["optima"]["initial_angle"]),
              "", "## Table III: Coulomb friction", "",
              "| quantity | paper | throw_cell | difference |", "| --- | --- | --- | --- |"]
    lines += motion_rows(p["table3"], t3, "I_Co [m/Nm]", 4)
    f8, f10 = s["fig8"], s["fig10"]
    lines += [
        row("throw_cell's own optimum x_r [m]", p["table3"]["optimal"]["release_x"],
            s["optima"]["coulomb"]),
        "", "Our Coulomb sensitivity changes sign at x_r = "
        f"{s['optima']['coulomb']:.4f} m rather than the paper's 0.284 m, so at 0.284 it is "
        "small but not minimal (see Fig. 7).", "",
        "Optimal release x found by the planner: " + ", ".join(
            f"{name} {x:.4f} m" for name, x in s["optima"].items()) + ".", "",
        "## Monte-Carlo (Fig. 8, eq. 60)", "",
        "| quantity | paper | throw_cell | difference |", "| --- | --- | --- | --- |",
        row("optimal variance [m²]", p["fig8"]["optimal_variance"], f8["optimal_variance"]),
        row("non-optimal variance [m²]", p["fig8"]["non_optimal_variance"],
            f8["non_optimal_variance"]),
        row("I_init ratio", p["fig8"]["index_ratio"], f8["index_ratio"]),
        row("std ratio", p["fig8"]["std_ratio"], f8["std_ratio"]), "",
        "## Coulomb friction from 0 to 1 (Fig. 10)", "",
        "| landing shift [m] | paper | throw_cell | difference |", "| --- | --- | --- | --- |",
        row("optimal (0.284)", p["fig10"]["optimal_shift"], f10["optimal_shift"]),
        row("non-optimal (0.330)", p["fig10"]["non_optimal_shift"], f10["non_optimal_shift"]),
        "", "## Both uncertainties at once (combined objective)", "",
    ]
    combined = s["campaigns"]["combined"]
    lines += [f"Release x {combined['release_x']:.4f} m; simulated mean "
              f"{combined['landing_mean']:.4f} m, std {combined['landing_std']:.4f} m; "
              f"linearized prediction mean {combined['predicted_landing_mean']:.4f} m, std "
              f"{combined['predicted_landing_std']:.4f} m.", ""]
    lines += beyond_lines(s["beyond"])
    lines += robustness_lines(s["robustness_map"])
    lines += model_lines(s["model"], s["trials"])
    lines += real_arms_lines(s["real_arms"])
    lines += calibration_lines(s["calibration"])
    lines += ["## Figures", ""]
    lines += [f"![{name}]({name})" for name in figures]
    lines += ["", "## Files", "", "- `summary.json`: every number above",
              "- `campaigns/<id>/trials.csv`, `summary.json`, `bag/` of each campaign", ""]
    return "\n".join(lines)
