"""What the numba kernels (`motion.kernel`, `sensitivity.kernel`, `throw_sim.kernel`) share."""

from __future__ import annotations

import ctypes
import ctypes.util
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numba
import numpy as np
from numba import njit

from throw_planner.model.arm import ArmModel

PARALLEL_SAMPLES = 20_000  # a batch with fewer samples runs on one thread: waking the
# others costs more than they save, and on a loaded machine far more
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters (malloc.h)
HEAP_BLOCK_LIMIT = 32 << 20  # [bytes] glibc's largest mmap threshold on 64 bits
KEPT_FREE_HEAP = 256 << 20  # [bytes] free heap kept before glibc trims it


_chosen = threading.local()  # the thread count this thread last set (numba's is per thread)
_launcher: ThreadPoolExecutor | None = None  # the one thread that starts parallel loops
_launcher_lock = threading.Lock()


def run_kernel(samples: int, kernel: Callable, *args):
    """kernel(*args): on the calling thread alone for fewer than PARALLEL_SAMPLES samples,
    else on all threads, started from the calling thread or, once
    `launch_from_one_thread` was called, from the launcher thread (the same for every
    caller, which waits for it without the GIL and gets the kernel's exceptions; a
    call from the launcher thread itself runs there, not queued behind itself)."""
    if samples < PARALLEL_SAMPLES:
        _use_threads(1)
        return kernel(*args)
    if _launcher is None or getattr(_chosen, "launcher", False):
        return _on_all_threads(kernel, args)
    return _launcher.submit(_on_all_threads, kernel, args).result()


def launch_from_one_thread() -> None:
    """From now on start every parallel loop from one launcher thread: for a process
    whose kernels are called from several threads (a node's executor).

    libgomp keeps a team of worker threads for each thread that starts parallel loops,
    and while it manages more threads than there are cores its workers stop spinning
    (GOMP_SPINCOUNT throttled to 100) and sleep after every loop. A planner node's four
    executor threads each kept a team: every parallel loop of a plan then waited for
    its worker to wake (the sweep's motion kernel about 1.5-2x slower than from one
    launcher). A program that calls from one thread (the CLI, the benchmarks) has one
    team anyway and is better off without the hand-over, which costs a thread's wake-up
    each loop."""
    global _launcher
    with _launcher_lock:
        if _launcher is None:
            _launcher = ThreadPoolExecutor(1, thread_name_prefix="throw_kernels",
                                           initializer=_mark_launcher)


def _mark_launcher() -> None:
    _chosen.launcher = True


def _on_all_threads(kernel: Callable, args: tuple):
    _use_threads(numba.config.NUMBA_NUM_THREADS)
    return kernel(*args)


def _use_threads(count: int) -> None:
    """numba.set_num_threads for this thread, only when its last choice differs: each get
    or set takes a process-wide lock (5% of a free-flight plan, which calls the kernels
    660 times)."""
    if getattr(_chosen, "count", None) != count:
        numba.set_num_threads(count)
        _chosen.count = count


def keep_freed_memory() -> bool:
    """Have glibc's malloc keep the memory that kernels free, for their next call.

    A fixed-flight plan allocates ~10 MB of arrays and frees them. By default glibc maps
    blocks above a dynamic threshold (128 kB, raised up to 32 MB as mapped blocks are
    freed) afresh and returns the top of its heap to the kernel once more than twice
    that is free: each plan then took about a thousand page faults, a fifth of its
    time. Fixed
    thresholds (blocks up to 32 MB from the heap, up to 256 MB of free heap kept) leave
    none. Process-wide, so entry points call it (the nodes, the CLI, the benchmarks),
    not imports. False where the C library has no mallopt (not glibc)."""
    try:
        mallopt = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    return bool(mallopt(M_MMAP_THRESHOLD, HEAP_BLOCK_LIMIT)
                and mallopt(M_TRIM_THRESHOLD, KEPT_FREE_HEAP))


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


# sincos: fdlibm's argument reduction and kernels (__kernel_sin, __kernel_cos), within an
# ulp of libm's sin and cos for |x| < 1e5 (test_compiled); no calls or branches, so a loop
# using it compiles to SIMD (this machine's numba has no SVML for libm's)
PIO2_HI = 1.57079632673412561417e00  # pi/2 to 33 bits: n * PIO2_HI is exact for |n| < 2^20
PIO2_LO = 6.07710050650619224932e-11  # pi/2 - PIO2_HI
TWO_OVER_PI = 6.36619772367581382433e-01
SIN_TERMS = (-1.66666666666666324348e-01, 8.33333333332248946124e-03,
             -1.98412698298579493134e-04, 2.75573137070700676789e-06,
             -2.50507602534068634195e-08, 1.58969099521155010221e-10)
COS_TERMS = (4.16666666666666019037e-02, -1.38888888888741095749e-03,
             2.48015872894767294178e-05, -2.75573143513906633035e-07,
             2.08757232129817482790e-09, -1.13596475577881948265e-11)


@njit(cache=True, inline="always", error_model="numpy")
def sincos(x: float) -> tuple[float, float]:
    """(sin x, cos x) from one reduction to r in [-pi/4, pi/4], x = r + n pi/2."""
    n = np.floor(x * TWO_OVER_PI + 0.5)
    r = (x - n * PIO2_HI) - n * PIO2_LO
    z = r * r
    s1, s2, s3, s4, s5, s6 = SIN_TERMS
    c1, c2, c3, c4, c5, c6 = COS_TERMS
    sine = r + r * z * (s1 + z * (s2 + z * (s3 + z * (s4 + z * (s5 + z * s6)))))
    half = 0.5 * z
    w = 1.0 - half
    cosine = w + (((1.0 - w) - half)
                  + z * z * (c1 + z * (c2 + z * (c3 + z * (c4 + z * (c5 + z * c6))))))
    quadrant = int(n) & 3
    odd = quadrant & 1  # sin and cos swap
    sine, cosine = (cosine, sine) if odd else (sine, cosine)
    sign_sine = 1.0 - (quadrant & 2)
    sign_cosine = 1.0 - ((quadrant + 1) & 2)
    return sign_sine * sine, sign_cosine * cosine


@njit(cache=True, inline="always", error_model="numpy")
def angle_differences(s1: float, c1: float, s2: float, c2: float, s3: float,
                      c3: float) -> tuple:
    """cos(a_j - a_k) and sin(a_j - a_k) of the link pairs 12, 13, 23 from the absolute
    angles' sines and cosines: (c12, c13, c23, s12, s13, s23)."""
    return (c1 * c2 + s1 * s2, c1 * c3 + s1 * s3, c2 * c3 + s2 * s3,
            s1 * c2 - c1 * s2, s1 * c3 - c1 * s3, s2 * c3 - c2 * s3)


@njit(cache=True, inline="always", error_model="numpy")
def joint_space(x: tuple) -> tuple:
    """S^T x S of a row-major 3x3 9-tuple: out[j, k] = sum over a >= j, b >= k of x[a, b]."""
    x00, x01, x02, x10, x11, x12, x20, x21, x22 = x
    o22 = x22
    o21 = x21 + o22
    o20 = x20 + o21
    o12 = x12 + o22
    o11 = x11 + o21 + o12 - o22
    o10 = x10 + o20 + o11 - o21
    o02 = x02 + o12
    o01 = x01 + o11 + o02 - o12
    o00 = x00 + o10 + o01 - o11
    return (o00, o01, o02, o10, o11, o12, o20, o21, o22)


def arm_arguments(arm: ArmModel) -> tuple:
    """The arm's dynamic parameters as the kernels take them: the couplings [P, Q]
    (2, 3, 3), the gravity moments [w, u] (2, 3), the viscous frictions and g."""
    return (np.stack([arm.coupling, arm.coupling_sine]),
            np.stack([arm.gravity_moment, arm.gravity_moment_sine]),
            np.asarray(arm.viscous_friction, dtype=float), float(arm.gravity))


@njit(cache=True, inline="always", error_model="numpy")
def rotated_couplings(coupling, c12: float, c13: float, c23: float, s12: float, s13: float,
                      s23: float) -> tuple:
    """A_jk = P_jk cos(a_j - a_k) + Q_jk sin(a_j - a_k) (the inertia in absolute angles)
    and B_jk = P_jk sin(a_j - a_k) - Q_jk cos(a_j - a_k) (its Coriolis factor) of the pairs
    12, 13, 23 (`ArmModel._rotated_couplings`), from coupling = [P, Q] (2, 3, 3)."""
    p12, p13, p23 = coupling[0, 0, 1], coupling[0, 0, 2], coupling[0, 1, 2]
    q12, q13, q23 = coupling[1, 0, 1], coupling[1, 0, 2], coupling[1, 1, 2]
    return (p12 * c12 + q12 * s12, p13 * c13 + q13 * s13, p23 * c23 + q23 * s23,
            p12 * s12 - q12 * c12, p13 * s13 - q13 * c13, p23 * s23 - q23 * c23)


@njit(cache=True, inline="always", error_model="numpy")
def inverse9(m: tuple) -> tuple:
    """The inverse of a 3x3 given as a row-major 9-tuple, by the adjugate, as a 9-tuple."""
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = m
    a00, a01, a02 = m11 * m22 - m12 * m21, m02 * m21 - m01 * m22, m01 * m12 - m02 * m11
    a10, a11, a12 = m12 * m20 - m10 * m22, m00 * m22 - m02 * m20, m02 * m10 - m00 * m12
    a20, a21, a22 = m10 * m21 - m11 * m20, m01 * m20 - m00 * m21, m00 * m11 - m01 * m10
    scale = 1.0 / (m00 * a00 + m01 * a10 + m02 * a20)  # one division: as dear as a dozen
    return (a00 * scale, a01 * scale, a02 * scale, a10 * scale, a11 * scale, a12 * scale,
            a20 * scale, a21 * scale, a22 * scale)
