"""The ROS user's path: the repository in a workspace's src/, built with colcon.

colcon does not look for packages inside a package's folder, so throw_interfaces
(inside the throw_cell package) is named with --base-paths, as the README says. The
venv's ROS wheels are the underlay. A node started from the install space answers a
plan over DDS; the launch file, run against stand-ins for launch and launch_ros,
names executables and a parameter file that the install space has.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
import types
from pathlib import Path

import pytest
from ros_harness import DEADLINE, wait_until

from throw_interfaces.srv import PlanThrow

# The build compiles the interfaces and the numba kernels (1-2 min idle, up to 5 min on a
# loaded machine): the module's hang guard is the build's own timeout.
pytestmark = [pytest.mark.dds, pytest.mark.timeout(900)]

REPO = Path(__file__).resolve().parents[1]
VENV = Path(sys.prefix)


@pytest.fixture(scope="module")
def workspace(tmp_path_factory) -> Path:
    """src/throw_cell holds the repository's files (as a clone would); built with colcon."""
    ws = tmp_path_factory.mktemp("ws")
    source = ws / "src" / "throw_cell"
    source.mkdir(parents=True)
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=REPO,
                           capture_output=True, text=True, check=True).stdout.split()
    for name in files:
        if (REPO / name).is_file():
            (source / name).parent.mkdir(parents=True, exist_ok=True)
            (source / name).write_bytes((REPO / name).read_bytes())
    env = dict(os.environ, AMENT_PREFIX_PATH=str(VENV), CMAKE_PREFIX_PATH=str(VENV),
               PATH=f"{VENV / 'bin'}:{os.environ['PATH']}")
    build = subprocess.run(
        [str(VENV / "bin" / "colcon"), "build", "--base-paths", "src/throw_cell",
         "src/throw_cell/throw_interfaces", "--cmake-args",
         f"-DPython3_EXECUTABLE={sys.executable}", "-DBUILD_TESTING=OFF"],
        cwd=ws, env=env, capture_output=True, text=True, timeout=900)
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    assert "2 packages finished" in build.stdout
    return ws


@pytest.fixture(scope="module")
def install_env(workspace) -> dict[str, str]:
    """The environment of `source install/setup.bash` over the venv underlay."""
    script = (f"export AMENT_PREFIX_PATH={VENV} CMAKE_PREFIX_PATH={VENV}; "
              f"source {workspace / 'install' / 'setup.bash'} && env -0")
    out = subprocess.run(["bash", "-c", script], capture_output=True, check=True).stdout
    return dict(item.split("=", 1) for item in out.decode().split("\0") if "=" in item)


def test_colcon_lists_only_the_outer_package_by_default(workspace):
    listed = subprocess.run([str(VENV / "bin" / "colcon"), "list", "--names-only"],
                            cwd=workspace, capture_output=True, text=True, check=True)
    assert listed.stdout.split() == ["throw_cell"]  # why the README names both base paths


def test_the_install_space_provides_both_packages(workspace, install_env):
    probe = subprocess.run(
        [sys.executable, "-c", "import throw_cell, throw_interfaces.srv, throw_planner; "
         "print(throw_cell.__file__); print(throw_interfaces.srv.__file__)"],
        env=install_env, cwd=workspace, capture_output=True, text=True, check=True)
    install = str(workspace / "install")
    for path in probe.stdout.split():
        assert path.startswith(install), path


def test_a_planner_node_from_the_install_space_answers(workspace, install_env, harness,
                                                      tmp_path):
    executable = workspace / "install" / "throw_cell" / "lib" / "throw_cell" / "planner_node"
    params = workspace / "install" / "throw_cell" / "share" / "throw_cell" / "config" / (
        "throw_cell.yaml")
    log = tmp_path / "planner.log"
    with open(log, "w") as output:  # a file, never a pipe that fills while nobody reads it
        node = subprocess.Popen([str(executable), "--ros-args", "--params-file", str(params),
                                 "-r", "__node:=colcon_planner", "-r",
                                 "plan_throw:=colcon_plan_throw", "-p", "plan_table:=false"],
                                env=install_env, cwd=workspace, stdout=output,
                                stderr=subprocess.STDOUT)
    try:
        client = harness.node.create_client(PlanThrow, "colcon_plan_throw")
        wait_until(client.service_is_ready, what="the installed planner_node")
        # the shipped default: free flight within [100, 100, 20] Nm
        response = harness.call(client, PlanThrow.Request(landing_x=4.0), 60)
        harness.destroy(client)
        assert response.success, response.message
        assert (response.plan.flight, response.plan.landing_x) == ("free", 4.0)
        assert max(response.plan.peak_torque[:2]) <= 100.0
    finally:
        node.send_signal(2)
        try:
            status = node.wait(DEADLINE)
        except subprocess.TimeoutExpired:
            node.kill()  # never left to answer in a later test
            node.wait()
            status = "still running"
        assert status == 0, log.read_text()[-2000:]


def launched_nodes(share: Path) -> list[dict]:
    """The Node(...) actions of the launch file, run against stand-in launch modules."""
    actions = []
    fakes = {
        "launch": types.SimpleNamespace(LaunchDescription=list),
        "launch.actions": types.SimpleNamespace(
            DeclareLaunchArgument=lambda name, **kwargs: ("argument", name, kwargs)),
        "launch.substitutions": types.SimpleNamespace(LaunchConfiguration=lambda name: name),
        "launch_ros.actions": types.SimpleNamespace(
            Node=lambda **kwargs: actions.append(kwargs) or kwargs),
        "ament_index_python.packages": types.SimpleNamespace(
            get_package_share_directory=lambda package: str(share.parent / package)),
    }
    saved = {name: sys.modules.get(name) for name in fakes}
    sys.modules.update(fakes)
    try:
        namespace: dict = {}
        launch_file = share / "launch" / "throw_cell.launch.py"
        exec(compile(launch_file.read_text(), str(launch_file), "exec"), namespace)
        description = namespace["generate_launch_description"]()
    finally:
        for name, module in saved.items():
            if module is None:
                sys.modules.pop(name)
            else:
                sys.modules[name] = module
    defaults = {item[1]: item[2]["default_value"] for item in description
                if isinstance(item, tuple)}
    assert Path(defaults["params_file"]).is_file(), defaults["params_file"]
    return actions


def test_the_launch_file_names_installed_executables_and_parameters(workspace):
    share = workspace / "install" / "throw_cell" / "share" / "throw_cell"
    ast.parse((share / "launch" / "throw_cell.launch.py").read_text())
    nodes = launched_nodes(share)
    lib = workspace / "install" / "throw_cell" / "lib" / "throw_cell"
    assert sorted(node["executable"] for node in nodes) == sorted(
        ["planner_node", "simulator_node", "monte_carlo_node", "recorder_node"])
    for node in nodes:
        assert node["package"] == "throw_cell"
        assert os.access(lib / node["executable"], os.X_OK), node["executable"]
        assert node["parameters"][0] == "params_file"
