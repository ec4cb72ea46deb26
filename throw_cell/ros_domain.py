"""A ROS domain of one's own on this machine, for the tests, the demo and the benchmarks.

Runs that share a domain hear each other's nodes (two suites each with a simulator_node
answer one client). A domain picked from the process id alone collides when two runs'
ids differ by a multiple of the range (it happened: 6892 and 7092); here a run claims its
domain with a lock file that it holds until it exits.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from pathlib import Path
from typing import IO

_claimed: list[IO] = []  # the lock files held, for the life of the process


def claim_domain(first: int, count: int, lock_dir: Path | None = None) -> int:
    """The first domain of [first, first + count), from one the process id picks, that no
    other process on this machine holds; this process holds it until it exits. The lock
    files are in lock_dir (default: the temporary directory, which every run shares)."""
    start = os.getpid() % count
    folder = Path(tempfile.gettempdir()) if lock_dir is None else Path(lock_dir)
    for offset in range(count):
        domain = first + (start + offset) % count
        lock = open(folder / f"throw_cell_ros_domain_{domain}.lock", "w")  # noqa: SIM115
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock.close()
            continue
        _claimed.append(lock)
        return domain
    raise RuntimeError(f"every ROS domain in [{first}, {first + count}) is held by another "
                       "run on this machine")
