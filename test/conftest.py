"""Shared fixtures: the paper's arm, task and planner settings (the shipped defaults)."""

import pytest

from throw_planner.arm import ArmModel
from throw_planner.ballistics import ThrowTask
from throw_planner.planner import PlannerConfig, Uncertainty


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
