"""The throw-cell console script, run as a user runs it."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # each test runs the CLI in a process of its own

THROW_CELL = Path(sys.executable).parent / "throw-cell"
PAPER = ("--flight", "fixed", "--torque-limits", "0", "0", "0")  # the paper's mode


def run(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    result = subprocess.run([str(THROW_CELL), *args], capture_output=True, text=True,
                            timeout=120)
    if check:
        assert result.returncode == 0, result.stderr
    return result


def test_plan_json_has_every_key():
    plan = json.loads(run("plan", *PAPER, "--json").stdout)
    assert set(plan) >= {"release_x", "release_y", "release_time", "release_velocity",
                         "release_orientation", "initial_angle_sensitivity",
                         "initial_angle_index", "coulomb_sensitivity", "coulomb_index",
                         "start_joint_angles", "peak_torque", "objective",
                         "predicted_landing_std", "sample_count"}
    assert plan["objective"] == "initial_angle" and plan["flight"] == "fixed"
    assert (plan["landing_x"], plan["landing_height"]) == (5.0, 0.0)
    assert plan["landing_velocity"] == pytest.approx([2.0, -12.0], abs=1e-9)
    assert plan["landing_time"] == pytest.approx(2.5, abs=1e-9)
    assert plan["flight_time"] == pytest.approx(2.5 - plan["release_time"], abs=1e-9)
    assert 0.25 <= plan["release_x"] <= 0.29
    assert plan["initial_angle_index"] == pytest.approx(36.1, rel=0.02)
    assert len(plan["initial_angle_sensitivity"]) == 3
    budget = {row["source"]: row for row in plan["uncertainty_budget"]}
    assert set(budget["link_mass_3"]) == {"source", "label", "sensitivity", "std", "variance",
                                          "shift", "share"}
    assert budget["link_mass_3"]["label"] == "mass of link3"
    assert budget["link_mass_3"]["std"] == 0.008  # the shipped default
    assert sum(row["share"] for row in budget.values()) == pytest.approx(1.0)
    assert plan["budget_rms_error"] > plan["predicted_landing_std"]  # eq. 59 is its part
    assert plan["budget_landing_shift"] == budget["coulomb_friction"]["shift"] != 0.0


def test_plan_text_prints_the_budget_largest_share_first():
    out = run("plan", *PAPER).stdout
    table = out[out.index("uncertainty budget"):].splitlines()[2:]
    shares = [float(next(word for word in line.split() if word.endswith("%")).rstrip("%"))
              for line in table]
    assert len(table) == 21 and shares == sorted(shares, reverse=True)  # every source
    masses = [line for line in table if line.split()[0] == "link_mass_1"]
    assert masses[0].endswith("mass of link1")  # in the arm's own names


def test_plan_fixed_release_text():
    out = run("plan", "--release-x", "0.18", *PAPER).stdout
    assert "x_r = 0.1800 m" in out and "I_init (eq. 57)      137." in out


def test_the_shipped_default_throws_anywhere():
    """A target the paper's parabola cannot reach: the planner chooses the flight."""
    plan = json.loads(run("plan", "--landing-x", "4.0", "--json").stdout)
    assert plan["flight"] == "free" and plan["landing_x"] == 4.0
    assert max(plan["peak_torque"][:2]) <= 100 and plan["peak_torque"][2] <= 20
    assert plan["initial_angle_index"] < 1.0  # the paper's optimum at 5 m: 36.2
    paper = run("plan", "--landing-x", "4.0", *PAPER, check=False)
    assert paper.returncode == 2 and "no feasible release" in paper.stderr


def paper_params(tmp_path, **planner) -> Path:
    path = tmp_path / "paper.yaml"
    path.write_text("/**:\n  ros__parameters:\n    planner:\n      flight: fixed\n"
                    "      torque_limits: [0.0, 0.0, 0.0]\n"
                    + "".join(f"      {key}: {value}\n" for key, value in planner.items()))
    return path


def test_sweep_json(tmp_path):
    candidates = json.loads(run("sweep", "--step", "0.05", "--params-file",
                                str(paper_params(tmp_path)), "--json").stdout)["candidates"]
    assert [round(c["release_x"], 3) for c in candidates] == [0.104, 0.154, 0.204, 0.254,
                                                             0.304, 0.354, 0.404, 0.454]
    assert candidates[0]["feasible"] is False and candidates[0]["initial_angle_index"] is None
    assert all(c["feasible"] for c in candidates[1:])


def test_montecarlo_json_and_csv(tmp_path):
    trials_csv = tmp_path / "trials.csv"
    result = json.loads(run("montecarlo", "--release-x", "0.264", "--trials", "300",
                            "--initial-angle-std", "0.005", "--coulomb-friction", "0",
                            "--seed", "3", "--csv", str(trials_csv), *PAPER,
                            "--json").stdout)
    assert result["trials"] == 300 and result["release_x"] == 0.264
    assert result["landing_std"] == pytest.approx(result["predicted_landing_std"], rel=0.15)
    with open(trials_csv) as stream:
        rows = list(csv.DictReader(stream))
    assert len(rows) == 300
    landings = [float(r["landing_x"]) for r in rows]
    assert sum(landings) / 300 == pytest.approx(result["landing_mean"], abs=1e-12)


def test_params_file_option(tmp_path):
    params = paper_params(tmp_path, objective="coulomb")
    plan = json.loads(run("plan", "--params-file", str(params), "--json").stdout)
    assert (plan["objective"], plan["flight"]) == ("coulomb", "fixed")


@pytest.mark.parametrize(("args", "fragment"), [
    (("montecarlo", "--release-x", "0.264", "--trials", "0"), "trials must be positive"),
    (("montecarlo", "--release-x", "0.264", "--initial-angle-std", "-1"),
     "initial_angle_std must be non-negative"),
    (("plan", "--release-x", "0.9", *PAPER), "release x = 0.9 is infeasible"),
    (("plan", "--objective", "fast"), "invalid choice: 'fast'"),
    (("plan", "--params-file", "/nonexistent.yaml"), "does not exist"),
])
def test_bad_input_is_one_line_and_exit_2(args, fragment):
    result = run(*args, check=False)
    assert result.returncode == 2
    assert fragment in result.stderr
    assert "Traceback" not in result.stderr


@pytest.mark.parametrize(("yaml_body", "fragment"), [
    ("arm:\n      link_lengths: [1.0, 0.0, 0.2]", "arm.link_lengths must be positive"),
    ("arm:\n      link_masses: [0.5, -1.0, 0.4]", "arm.link_masses must be positive"),
    ("task:\n      landing_velocity: [-2.0, -12.0]", "v_x must be positive"),
    ("task:\n      landing_velocity: [2.0, 12.0]", "v_y must be negative"),
    ("planner:\n      release_x_range: [0.3, 0.3]", "min < max"),
])
def test_bad_params_file_is_one_line_and_exit_2(tmp_path, yaml_body, fragment):
    params = tmp_path / "p.yaml"
    params.write_text("/**:\n  ros__parameters:\n    " + yaml_body + "\n")
    result = run("plan", "--params-file", str(params), check=False)
    assert result.returncode == 2
    assert fragment in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_free_flight_plan_and_campaign_for_a_raised_target():
    target = ("--flight", "free", "--landing-x", "3.0", "--landing-height", "0.5",
              "--torque-limits", "100", "100", "20")
    plan = json.loads(run("plan", *target, "--json").stdout)
    assert (plan["flight"], plan["landing_x"], plan["landing_height"]) == ("free", 3.0, 0.5)
    assert plan["landing_velocity"][1] < 0 and plan["release_y"] > 0.5
    assert max(plan["peak_torque"][:2]) <= 100 and plan["peak_torque"][2] <= 20
    assert plan["search"]["refine_gain"] >= 1.0
    campaign = json.loads(run("montecarlo", "--objective", "initial_angle", *target,
                              "--trials", "2000", "--initial-angle-std", "0.005",
                              "--coulomb-friction", "0", "--json").stdout)
    assert campaign["flight"] == "free" and campaign["landing_height"] == 0.5
    assert abs(campaign["nominal_landing"] - 3.0) < 5e-3
    assert campaign["landing_std"] == pytest.approx(campaign["second_order_landing_std"],
                                                    rel=0.05)
    assert campaign["predicted_landing_std"] < 0.5 * campaign["landing_std"]  # first order


def test_free_flight_without_torque_limits_names_the_parameter():
    result = run("plan", "--flight", "free", "--torque-limits", "0", "0", "0", check=False)
    assert result.returncode == 2
    assert "free flight needs planner.torque_limits" in result.stderr
