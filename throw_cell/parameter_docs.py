"""docs/parameters.md, generated from the parameter schema (`params.PARAMETERS` and each
node's `NODE_PARAMETERS`): `python -m throw_cell.parameter_docs > docs/parameters.md`.
A test fails when the file is stale or a parameter lacks a description."""

from __future__ import annotations

import json
import re
import sys
from collections.abc import Iterable

from throw_cell.params import PARAMETERS, ParameterSpec

NODES = ("planner_node", "simulator_node", "monte_carlo_node", "recorder_node")
UNIT = re.compile(r"\[([^\],]*[A-Za-z/^%][^\],]*)\]")  # "[m]", "[Nms/rad]", not "[lower, upper]"

HEADER = """# Parameters

Generated from the parameter schema by `python -m throw_cell.parameter_docs >
docs/parameters.md`; `test/test_docs.py` fails when this file is stale.

Every node declares the cell's parameters with descriptors (type, range, choices) and
reads them from the `/**:` section of a parameter file (`config/throw_cell.yaml`; the real
arms' `config/ur5.yaml`, `config/panda.yaml`), so that the planner, the simulators and the
Monte-Carlo node share one arm and one task. A node's own parameters go under its name.
A wrong value is refused with a log line naming the parameter (at start-up the node exits
with status 2); changes at run time (`set_parameters`) apply to the next request.
Arrays of three are per joint, base to tool.
"""


def unit(spec: ParameterSpec) -> str:
    """The unit the description gives in brackets, if any."""
    found = UNIT.search(spec.description)
    return found.group(1) if found else ""


def value_range(spec: ParameterSpec) -> str:
    if spec.choices:
        return " \\| ".join(f"`{choice}`" for choice in spec.choices)
    if spec.minimum is None and spec.maximum is None:
        return ""
    low = "" if spec.minimum is None else f"{spec.minimum:g}"
    high = "" if spec.maximum is None else f"{spec.maximum:g}"
    return f"[{low}, {high}]"


def table(specs: Iterable[ParameterSpec]) -> list[str]:
    rows = ["| name | type | default | unit | range | description |",
            "| --- | --- | --- | --- | --- | --- |"]
    for spec in specs:
        description = spec.description.replace("|", "\\|").replace("<", "&lt;")
        rows.append(f"| `{spec.name}` | {spec.type_name} | `{json.dumps(spec.default)}` "
                    f"| {unit(spec)} "
                    f"| {value_range(spec)} | {description} |")
    return rows


def node_parameters() -> dict[str, tuple[ParameterSpec, ...]]:
    """Each node's own parameters (importing the nodes needs rclpy, not a ROS graph)."""
    from importlib import import_module

    return {node: import_module(f"throw_cell.{node}").NODE_PARAMETERS for node in NODES}


def render() -> str:
    lines = [HEADER, "## The cell's (`/**:`)", "", *table(PARAMETERS)]
    for node, specs in node_parameters().items():
        lines += ["", f"## {node}", "", *table(specs)]
    return "\n".join(lines) + "\n"


def main() -> int:
    sys.stdout.write(render())
    return 0


if __name__ == "__main__":
    sys.exit(main())
