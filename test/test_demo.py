"""`throw-cell demo --quick`, run for real: every figure, the numbers, the bags."""

import json
import os
import struct
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from ros_harness import CONFIG, paper_config, plan_torques

from throw_cell.params import load_config
from throw_planner.search.planner import plan_throw

pytestmark = pytest.mark.dds

FIGURES = ["fig5_arm_motion.png", "fig6_initial_angle_index.png",
           "fig7_coulomb_sensitivity.png", "fig8_landing_histograms.png",
           "fig9_flight_loci.png", "fig10_coulomb_loci.png", "torques_optimal.png",
           "combined_objective.png", "uncertainty_budgets.png", "beyond_the_paper.png",
           "robustness_map.png", "real_arms.png", "calibration.png",
           "calibration_budgets.png"]
TRIALS = 40


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("demo")
    out = folder / "run"
    result = subprocess.run([str(Path(sys.executable).parent / "throw-cell"), "demo",
                             "--quick", "--trials", str(TRIALS), "--out", str(out),
                             "--domain-id", os.environ["ROS_DOMAIN_ID"]],  # this run's
                            capture_output=True, text=True, timeout=300,
                            env={**os.environ, "ROS_HOME": str(folder / "ros_home")})
    assert result.returncode == 0, result.stderr[-3000:]
    assert "[16/16] writing the report" in result.stderr
    return out


def png_size(path: Path) -> tuple[int, int]:
    header = path.read_bytes()[:24]
    assert header[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", header[16:24])


@pytest.mark.parametrize("name", FIGURES)
def test_every_figure_is_a_sensible_png_referenced_by_the_report(report, name):
    width, height = png_size(report / name)
    assert width >= 500 and height >= 300
    assert f"({name})" in (report / "report.md").read_text()


def test_summary_holds_the_papers_numbers(report):
    summary = json.loads((report / "summary.json").read_text())
    table2, table3 = summary["table2"], summary["table3"]
    assert table2["optimal"]["index"] == pytest.approx(36.1, rel=0.02)
    assert table2["non_optimal"]["index"] == pytest.approx(139.2, rel=0.02)
    assert table2["optimal"]["release_y"] == pytest.approx(0.912, abs=5e-4)
    assert table3["non_optimal"]["index"] == pytest.approx(0.635, rel=0.2)
    assert 0.25 <= summary["optima"]["initial_angle"] <= 0.29
    assert 0.27 <= summary["optima"]["coulomb"] <= 0.30
    assert summary["fig10"]["non_optimal_shift"] == pytest.approx(-0.548, rel=0.05)
    assert summary["trials"] == TRIALS


def test_campaign_bags_hold_every_landing_and_every_state(report):
    from rosbags.rosbag2 import Reader

    from throw_cell.bag import cell_typestore

    typestore = cell_typestore()
    config = paper_config()
    summary = json.loads((report / "summary.json").read_text())
    for name in ("optimal", "non_optimal"):
        campaign = summary["campaigns"][name]
        plan = plan_throw(config.arm, config.task, config.planner, config.uncertainty,
                          release_x=campaign["release_x"])
        samples = len(plan_torques(plan))
        landings, moving = 0, 0
        with Reader(campaign["bag_path"]) as reader:
            for connection, _, raw in reader.messages():
                if connection.topic == "/landing":
                    landings += 1
                elif connection.topic.endswith("joint_states"):  # both arms' streams
                    message = typestore.deserialize_cdr(raw, connection.msgtype)
                    moving += any(v != 0.0 for v in message.velocity)
            topics = {c.topic for c in reader.connections}
        assert landings == TRIALS
        assert "/simulator_node_2/joint_states" in topics
        # every throw's state stream whole: all samples but the resting first one
        assert moving == TRIALS * (samples - 1)


def test_the_cell_learns_its_arm_and_lands_the_replanned_throw(report):
    """Calibration: a true arm 0.1 m or more off the target with the nominal plan; its 20
    recorded throws identified (90% of the intervals or more hold the truth); the
    re-planned throw within 5 mm on average, its spread no wider."""
    calibration = json.loads((report / "summary.json").read_text())["calibration"]
    before, after = calibration["before"], calibration["after"]
    assert calibration["throws"] == 20
    assert abs(before["bias"]) > 0.1
    assert abs(after["bias"]) <= 0.005
    assert after["landing_std"] <= before["landing_std"]
    assert calibration["intervals_holding_the_truth"] >= 0.9 * len(calibration["parameters"])
    assert "## Calibration: the cell learns its arm" in (report / "report.md").read_text()


def test_a_second_run_never_overwrites_the_first(report):
    from throw_cell.demo import run_folder

    again = run_folder(report)
    assert again != report and again.name == f"{report.name}-2"


def test_the_demo_reproduces_the_paper_with_its_two_sources_only(tmp_path):
    from throw_cell.demo import suite_params

    shipped = load_config(CONFIG).uncertainty
    assert shipped.link_mass_std != (0.0, 0.0, 0.0)  # the shipped budget has them
    demo = load_config(suite_params(CONFIG, tmp_path, 2)).uncertainty
    assert (demo.initial_angle_std, demo.coulomb_friction) == (
        shipped.initial_angle_std, shipped.coulomb_friction)
    assert all(std == 0.0 for source, std in demo.source_stds().items()
               if not source.startswith(("initial_angle", "coulomb")))
    # ... while the Monte-Carlo node keeps them, for the all-source campaign (last: it wins)
    document = yaml.safe_load((tmp_path / "params.yaml").read_text())
    assert list(document).index("monte_carlo_node") > list(document).index("/**")
    model = document["monte_carlo_node"]["ros__parameters"]["uncertainty"]
    assert model["link_mass_std"] == list(shipped.link_mass_std)
    assert model["payload_mass_std"] == 0.0  # the paper's ball is massless


def test_beyond_the_paper_the_free_flight_lands_far_tighter(report):
    """The same target and sigma through the simulators, the flight chosen by the planner
    within the default torque limits."""
    beyond = json.loads((report / "summary.json").read_text())["beyond"]
    paper, free = beyond["paper_optimum"], beyond["free_flight"]
    assert free["flight"] == "free" and paper["flight"] == "fixed"
    assert max(free["peak_torque"][:2]) <= 100.0 and free["peak_torque"][2] <= 20.0
    assert paper["landing_std"] > 20 * free["landing_std"]
    assert abs(free["landing_mean"] - 5.0) < 2e-3
    # the free flight's spread is second order (its first-order terms almost vanish)
    assert free["landing_std"] == pytest.approx(free["second_order_landing_std"], rel=0.5)
    assert "## Beyond the paper: the planner chooses the flight" in (
        report / "report.md").read_text()


def test_the_robustness_map_plans_every_target_and_beats_the_paper(report):
    """--quick: 100 Nm, targets 2, 5, 8 m on the floor and 3, 6 m at 0.5 m."""
    robustness = json.loads((report / "summary.json").read_text())["robustness_map"]
    points = robustness["points"]
    assert [(p["landing_x"], p["landing_height"]) for p in points] == [
        (2.0, 0.0), (5.0, 0.0), (8.0, 0.0), (3.0, 0.5), (6.0, 0.5)]
    for p in points:
        assert "reason" not in p, p
        assert p["std_low"] <= p["simulated_std"] <= p["std_high"]
        assert max(p["peak_torque"][:2]) <= 100.0 and p["peak_torque"][2] <= 20.0
        assert p["planning_time"] > 0 and p["trials"] == TRIALS
    at_target = next(p for p in points if p["landing_x"] == 5.0)
    paper = robustness["paper"]
    assert paper["landing_x"] == 5.0 and paper["simulated_std"] > 3 * at_target["simulated_std"]
    report_text = (report / "report.md").read_text()
    assert "### The robustness map" in report_text and "| 100, 100, 20 | (6, 0.5) |" in report_text


def test_every_model_source_is_checked_and_budgeted(report):
    model = json.loads((report / "summary.json").read_text())["model"]
    # the linearized sensitivities against the plant's own central differences (eq. 53),
    # within 1%; the release delay's slope within 2% (0.99%: the plant's end-effector
    # is not exactly where the plan's is at the release; the bound for delays)
    for difference in model["differences"]:
        bound = 0.02 if difference["source"] == "release_delay" else 0.01
        assert difference["linearized"] == pytest.approx(difference["plant"], rel=bound), (
            difference)
    budgets = model["budgets"]
    stds = [b["landing_std"] for b in budgets.values()]
    assert stds[2] < stds[1] < stds[0]  # combined over every source is the most robust
    assert budgets["paper optimum"]["variance_by_kind"]["link_mass"] > 0
    for name, campaign in model["campaigns"].items():
        assert campaign["landing_std_low"] < campaign["landing_std"] < (
            campaign["landing_std_high"]), name
        assert campaign["landing_std"] == pytest.approx(campaign["predicted_landing_std"],
                                                        rel=0.5), name
    report_text = (report / "report.md").read_text()
    assert "## Every model uncertainty (beyond the paper)" in report_text
    assert "paper optimum (through the simulators)" in report_text


def test_real_arms_are_thrown_within_their_limits_and_name_their_reach(report):
    """--quick: each robot at 0.55, 0.75 and 1.0 m on the floor and 0.6 m in a 0.3 m bin;
    1.0 m is beyond both arms' limits."""
    summary = json.loads((report / "summary.json").read_text())["real_arms"]
    for robot in ("ur5", "panda"):
        points = summary["robots"][robot]["points"]
        assert [(p["landing_x"], p["landing_height"]) for p in points] == [
            (0.55, 0.0), (0.75, 0.0), (1.0, 0.0), (0.6, 0.3)]
        for p in points:
            if p["landing_x"] == 1.0:
                assert "the nearest grid throw needs" in p["binding"], p
                assert float(p["binding"].split("needs ")[1].split()[0]) > 1.0, p
                continue
            assert "reason" not in p, p
            assert p["std_low"] <= p["simulated_std"] <= p["std_high"]
            # the servos leave a std below a micrometre, the size of the plant's own
            # integration and of the plan's interpolated torques (docs/method.md, Known
            # limits): a micrometre is the resolution
            assert abs(p["landing_mean"] - p["landing_x"]) < max(3 * p["simulated_std"], 1e-6)
            assert max(p["speed_fraction"]) <= 1.0 and max(p["torque_fraction"]) <= 1.0
    assert [row["landing_x"] for row in summary["floor_cost"]] == [3.0, 5.0]
    report_text = (report / "report.md").read_text()
    assert "## Real arms" in report_text and "### What the floor costs the paper's arm" in (
        report_text)
