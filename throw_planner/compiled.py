"""What the compiled kernels (`motion_kernel`, `sensitivity_kernel`) share (numba)."""

from __future__ import annotations

import threading
from contextlib import contextmanager

import numba
import numpy as np
from numba import njit

from throw_planner.arm import ArmModel

PARALLEL_SAMPLES = 20_000  # a batch with fewer samples runs on one thread: waking the
# others costs more than they save, and on a loaded machine far more


_chosen = threading.local()  # the thread count threads_for last set on this thread


@contextmanager
def threads_for(samples: int):
    """Run the compiled loops inside on one thread for fewer than PARALLEL_SAMPLES samples,
    else on all. numba's setting is per calling thread; each get or set of it takes a
    process-wide lock (5% of a free-flight plan, which calls the kernels 660 times), so it
    is set only when this thread's last choice differs, and left so afterwards."""
    count = 1 if samples < PARALLEL_SAMPLES else numba.config.NUMBA_NUM_THREADS
    if getattr(_chosen, "count", None) != count:
        numba.set_num_threads(count)
        _chosen.count = count
    yield


@njit(cache=True, inline="always")
def balanced(iteration: int, count: int) -> int:
    """The candidate of a parallel loop's iteration: the first and the last alternate.

    numba hands each thread one contiguous share of the iterations, fixed in advance
    (its chunk size does not change that under the OpenMP layer), and a batch's motions
    grow longer along it: the first half of the paper's sweep holds 34% of its samples,
    and one thread idled a third of the time. Alternating, every share holds short and
    long motions alike (50% each for that sweep).
    """
    half = iteration // 2
    return half if iteration % 2 == 0 else count - 1 - half


def arm_arguments(arm: ArmModel) -> tuple:
    """The arm's dynamic parameters as the kernels take them."""
    return (arm.coupling, arm.gravity_moment, np.asarray(arm.viscous_friction, dtype=float),
            float(arm.gravity))


@njit(cache=True, inline="always", error_model="numpy")
def inverse3(m, out):
    """out = m^-1 for a 3x3 m, by the adjugate."""
    out[0, 0] = m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1]
    out[0, 1] = m[0, 2] * m[2, 1] - m[0, 1] * m[2, 2]
    out[0, 2] = m[0, 1] * m[1, 2] - m[0, 2] * m[1, 1]
    out[1, 0] = m[1, 2] * m[2, 0] - m[1, 0] * m[2, 2]
    out[1, 1] = m[0, 0] * m[2, 2] - m[0, 2] * m[2, 0]
    out[1, 2] = m[0, 2] * m[1, 0] - m[0, 0] * m[1, 2]
    out[2, 0] = m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0]
    out[2, 1] = m[0, 1] * m[2, 0] - m[0, 0] * m[2, 1]
    out[2, 2] = m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]
    det = m[0, 0] * out[0, 0] + m[0, 1] * out[1, 0] + m[0, 2] * out[2, 0]
    for a in range(3):
        for b in range(3):
            out[a, b] /= det
