"""Shared fixtures: the paper's arm, task and planner settings (the shipped defaults).

ROS tests are isolated per run: a domain id of their own, localhost-only discovery and
a ROS_HOME of the run's (plan-table caches, logs), set here before anything initializes
rclpy, and inherited by the nodes they start.
The test process takes the nodes' Fast DDS profile (`use_fast_dds_profile`).
"""

import atexit
import os
import shutil
import tempfile
from pathlib import Path

import pytest

from throw_cell.ros_domain import claim_domain
from throw_planner.model.arm import ArmModel
from throw_planner.motion.ballistics import ThrowTask
from throw_planner.search.planner import PlannerConfig, Uncertainty


@pytest.fixture(scope="session")
def arm() -> ArmModel:
    return ArmModel()


@pytest.fixture(scope="session")
def task() -> ThrowTask:
    return ThrowTask()


@pytest.fixture(scope="session")
def planner_config() -> PlannerConfig:
    return PlannerConfig()


@pytest.fixture(scope="session")
def uncertainty() -> Uncertainty:
    return Uncertainty()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    """A failed test that uses a cell of node processes reports the cell's state too, and
    the first failed test of a module's `throw-cell up` suite reports its nodes' stacks:
    CI keeps the test output, not the nodes' logs."""
    report = yield
    funcargs = getattr(item, "funcargs", {})
    cell = funcargs.get("cell")
    if report.failed and hasattr(cell, "describe"):
        crash = getattr(report.longrepr, "reprcrash", None)  # the assertion, not its locals
        report.sections.append(("cell (ros_harness.Cell.describe)", cell.describe(
            crash.message if crash else str(report.longrepr))))
    suite, harness = funcargs.get("suite"), funcargs.get("harness")
    if report.failed and suite is not None and harness is not None and not getattr(
            suite, "described", False):  # once a module: later failures are often the same
        from ros_harness import describe_suite

        suite.described = True
        report.sections.append(("suite (ros_harness.describe_suite)",
                                describe_suite(suite, harness)))
    return report


def pytest_collection_modifyitems(items) -> None:
    """A test that talks to nodes (it takes `harness`) is a DDS test, marked or not."""
    for item in items:
        if "harness" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.dds)


@pytest.fixture(scope="module")
def harness(request):
    """A ROS client node of the test module's own, spinning in the background."""
    from ros_harness import Harness  # rclpy only for the tests that talk to nodes

    h = Harness(f"{request.module.__name__}_client")
    yield h
    h.close()


os.environ["ROS_DOMAIN_ID"] = str(claim_domain(1, 200))  # this run's, free of the others
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ["ROS_HOME"] = tempfile.mkdtemp(prefix="throw_cell_ros_home_")
atexit.register(shutil.rmtree, os.environ["ROS_HOME"], ignore_errors=True)
from ros_harness import use_fast_dds_profile  # noqa: E402 (after the variables above)

use_fast_dds_profile(Path(__file__).resolve().parents[1] / "config" / "fastdds.xml")
