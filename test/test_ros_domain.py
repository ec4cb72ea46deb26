"""A run's ROS domain is its own on this machine (throw_cell.ros_domain).

The tests lock in a folder of their own: in the shared one they would take domains from,
or be refused by, another test run on the machine.
"""

import subprocess
import sys

from throw_cell.ros_domain import claim_domain

CLAIM = ("import sys; from throw_cell.ros_domain import claim_domain; "
         "print(claim_domain(int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]))")


def test_a_domain_held_by_another_process_is_not_claimed(tmp_path):
    """Another process holds one domain of a range of two: this one gets the other."""
    holder = subprocess.Popen([sys.executable, "-c", CLAIM + "; sys.stdin.read()", "230", "2",
                               str(tmp_path)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              text=True)
    try:
        held = int(holder.stdout.readline())
        assert held in (230, 231)
        assert claim_domain(230, 2, tmp_path) == 461 - held
    finally:
        holder.communicate("")


def test_a_domain_comes_free_when_its_holder_exits(tmp_path):
    ended = subprocess.run([sys.executable, "-c", CLAIM, "233", "1", str(tmp_path)],
                           capture_output=True, text=True, check=True)
    assert int(ended.stdout) == 233
    assert claim_domain(233, 1, tmp_path) == 233  # the exited process let it go
