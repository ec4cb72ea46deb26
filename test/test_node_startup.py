"""Nodes given malformed parameters refuse to start with one line naming the parameter.

Each case starts the real node process with a parameter file (or -p) and reads what
it prints: exit status 2, one line, no traceback.
"""

from __future__ import annotations

import subprocess
import sys

import pytest
from ros_harness import DEADLINE

pytestmark = pytest.mark.dds

NODES = {"planner_node": "throw_cell.planner_node",
         "simulator_node": "throw_cell.simulator_node",
         "monte_carlo_node": "throw_cell.monte_carlo_node",
         "recorder_node": "throw_cell.recorder_node"}

SHARED = "/**:\n  ros__parameters:\n"


@pytest.mark.parametrize(("node", "text", "message"), [
    ("planner_node", SHARED + "    arm:\n      link_masses: [1, 2, 3]\n",
     "parameter 'arm.link_masses' must be double_array, got integer_array [1, 2, 3] "
     "(write doubles with a decimal point, e.g. 1.0)"),
    ("planner_node", SHARED + "    task:\n      landing_x: five\n",
     "parameter 'task.landing_x' must be double, got string 'five'"),
    ("planner_node", SHARED + "    arm:\n      link_masses: [0.5, -0.5, 0.4]\n",
     "arm.link_masses must be positive, got [0.5, -0.5, 0.4]"),
    ("planner_node", SHARED + "    arm:\n      link_lenghts: [1.0, 1.0, 0.2]\n",
     "unknown parameter 'arm.link_lenghts' (did you mean 'arm.link_lengths'?)"),
    ("planner_node", "/**:\n  arm:\n    gravity: 9.81\n",
     "section '/**' needs a 'ros__parameters:' mapping"),
    ("planner_node", SHARED + "    arm:\n      gravity:\n",
     "parameter 'arm.gravity' (section '/**') has no value"),
    ("planner_node", SHARED + "    arm:\n      link_lengths: [1.0, 1.0]\n",
     "parameter 'arm.link_lengths' must have 3 entries, got 2"),
    ("planner_node", SHARED + "    arm: [1.0\n", "is not valid YAML"),
    ("simulator_node", "simulator_node:\n  ros__parameters:\n    real_time_factr: 1.0\n",
     "unknown parameter 'real_time_factr' (did you mean 'real_time_factor'?)"),
    ("simulator_node", "simulator_node:\n  ros__parameters:\n    idle_rate: 0.0\n",
     "parameter 'idle_rate' = 0.0 is outside [0.1, 100.0]"),
    ("monte_carlo_node", "monte_carlo_node:\n  ros__parameters:\n    goals_per_simulator: 0\n",
     "parameter 'goals_per_simulator' = 0 is outside [1, 100]"),
    ("recorder_node", "recorder_node:\n  ros__parameters:\n    settle_time: -1.0\n",
     "parameter 'settle_time' = -1.0 is outside [0.0, 60.0]"),
    ("recorder_node", SHARED + "    arm:\n      masses: [0.5, 0.5, 0.4]\n",
     "unknown parameter 'arm.masses'"),
])
def test_malformed_parameter_file_is_refused(tmp_path, node, text, message):
    path = tmp_path / "params.yaml"
    path.write_text(text)
    result = subprocess.run([sys.executable, "-m", NODES[node], "--ros-args",
                             "--params-file", str(path)], capture_output=True, text=True,
                            timeout=DEADLINE)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 2, result.stderr
    assert lines[0].startswith(f"[{node}] cannot start: ")
    assert message in lines[0], lines[0]
    assert "Traceback" not in result.stderr
    if "YAML" not in message:  # YAML's own message spans lines; everything else is one
        assert len(lines) == 1, result.stderr


def test_bad_command_line_parameter_is_refused():
    result = subprocess.run([sys.executable, "-m", NODES["planner_node"], "--ros-args",
                             "-p", "arm.gravity:=-1.0"], capture_output=True, text=True,
                            timeout=DEADLINE)
    assert result.returncode == 2
    assert result.stderr.strip() == ("[planner_node] cannot start: parameter 'arm.gravity' "
                                     "= -1.0 is outside [0.0, 100.0]")
