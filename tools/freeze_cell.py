"""Freeze every node of a cell and an observer together, as a stalled VM does, and report
which action servers and services the observer still does not see after the resume.

A participant that hears nothing from another for that one's lease drops it; one that
was dropped but did not drop the others in turn is not sent their endpoints again
(Fast DDS issues #155, #457), and stays unseen. config/fastdds.xml's lease is what this
measures: with every lease 2 s, freezes of 3 s can leave servers unseen for 15 s and
more; with the shipped 10 s (the recorder's 2 s), none of 15 freezes of 3 s and none of 9
of 5 s did.

usage: .venv/bin/python tools/freeze_cell.py [--freeze S] [--cells N] [--repeats N]
       [--profile XML] [--node-profile XML] [--watch S]   (about 1 min a cell)
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--freeze", type=float, default=3.0, help="seconds frozen")
    parser.add_argument("--repeats", type=int, default=3,
                        help="freezes of one cell (the first ones after start-up lose most)")
    parser.add_argument("--cells", type=int, default=4, help="cells, one after the other")
    parser.add_argument("--profile", type=Path, default=REPO / "config" / "fastdds.xml",
                        help="the observer's Fast DDS profile (the nodes choose their own)")
    parser.add_argument("--node-profile", type=Path,
                        help="one Fast DDS profile for every node instead of their own")
    parser.add_argument("--watch", type=float, default=15.0,
                        help="seconds after each resume that a server may take to be seen")
    options = parser.parse_args()

    os.environ["ROS_DOMAIN_ID"] = str(150 + os.getpid() % 50)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    sys.path.insert(0, str(REPO / "test"))
    from ros_harness import (
        SIMULATORS,
        Cell,
        Harness,
        suite_params,
        use_fast_dds_profile,
        wait_until,
    )

    from throw_cell.node_support import LockedActionClient
    from throw_interfaces.action import ExecuteThrow, RunMonteCarlo
    from throw_interfaces.srv import StartRecording

    use_fast_dds_profile(options.profile)  # this process's; the nodes choose their own
    if options.node_profile:
        os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(options.node_profile)
    freezes = unseen_after = 0
    for cell_number in range(1, options.cells + 1):
        work = Path(tempfile.mkdtemp(prefix="freeze_cell_"))
        cell = Cell(suite_params(work), simulators=2, log=work / "cell.log")
        harness = Harness("freeze_observer")  # after the nodes, as a test's client often is
        node = harness.node
        actions = {name: LockedActionClient(node, ExecuteThrow, f"/{name}/execute_throw")
                   for name in SIMULATORS}
        actions["monte_carlo_node"] = LockedActionClient(node, RunMonteCarlo,
                                                         "run_monte_carlo")
        recorder = node.create_client(StartRecording, "/recorder_node/start")
        seen = {**{name: client.server_is_ready for name, client in actions.items()},
                "recorder_node": recorder.service_is_ready}
        try:
            try:
                wait_until(lambda seen=seen: all(ready() for ready in seen.values()), timeout=30.0,
                           what=f"cell {cell_number}'s servers")
            except AssertionError as error:
                print(f"{error} (see {work / 'cell.log'})")
                return 1
            pids = " ".join(str(n.process.pid) for n in cell.nodes.values())
            pids += f" {os.getpid()}"
            for repeat in range(1, options.repeats + 1):
                subprocess.Popen(["bash", "-c", f"kill -STOP {pids}; sleep {options.freeze}; "
                                                f"kill -CONT {pids}"])
                time.sleep(options.freeze + 0.5)  # this process is frozen meanwhile
                resumed, missed = time.monotonic(), set()
                while time.monotonic() - resumed < options.watch:
                    missed |= {name for name, ready in seen.items() if not ready()}
                    time.sleep(0.05)
                unseen = sorted(name for name, ready in seen.items() if not ready())
                freezes += 1
                unseen_after += bool(unseen)
                print(f"cell {cell_number}, freeze {repeat}: unseen for a moment "
                      f"{sorted(missed) or 'none'}; after {options.watch:g} s "
                      f"{unseen or 'none'}", flush=True)
        finally:
            cell.stop()
            harness.close()
    print(f"{unseen_after} of {freezes} freezes of {options.freeze:g} s left a server unseen "
          f"after {options.watch:g} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
