"""Compile (or load from numba's cache) every kernel at once."""

from __future__ import annotations

import time

import numpy as np

from ._jit import HAVE_NUMBA
from .descriptors import distance_inverse_rows, distance_power_rows, harmonic_power, plane_variance
from .eof_columns import residuals_jacobian
from .extended import ORTHOGONAL, ext_residuals_jacobian
from .marquardt import lm, lm_ext
from .orthogonal import orthogonal3
from .rim import rim_gaps


def warmup() -> float:
    """Compile (or load from numba's cache) every kernel now; returns the seconds it took.

    The first call in a fresh environment compiles for a while (tens of seconds on a busy
    2-core machine); later processes load the cached machine code in a fraction of a second.
    Test suites and servers call this once at start so that no timed request pays for it.
    """
    t0 = time.perf_counter()
    if not HAVE_NUMBA:
        return 0.0
    from ..contour import grid_table  # the 2D foot search's table (a numpy helper)

    rng = np.random.default_rng(0)
    for d, n in ((3, 11), (2, 6)):
        xt = np.ascontiguousarray(rng.normal(size=(d, 16)))
        theta = np.zeros(n)
        theta[d:d + (2 if d == 3 else 1)] = 1.0
        r0 = np.eye(3)
        lo, hi = np.full(n, -1e6), np.full(n, 1e6)
        sw = np.empty(0)
        r = np.empty(16)
        jac = np.empty((n, 16))
        residuals_jacobian(xt, sw, theta, r0, 2, True, r, jac)
        residuals_jacobian(xt, np.ones(16), theta, r0, 2, False, r, jac)
        lm(xt, sw, theta, r0, 2, lo, hi, 1, 1e-3, 1e-6, False)
        lm(xt, np.ones(16), theta, r0, 2, lo, hi, 1, 1e-3, 1e-6, False)
    # extended models (shapelib.extended_problem): 3D spline EOFs, 2D ones, 2D orthogonal
    for d, pe, po, codes in ((3, 2, 3, (2,)), (2, 3, 0, (1, ORTHOGONAL))):
        xt = np.ascontiguousarray(rng.normal(size=(d, 16)))
        n = (9 if d == 3 else 5) + pe + po
        theta = np.zeros(n)
        theta[d:d + pe + po] = 1.0
        spec = (np.eye(pe), np.eye(po) if d == 3 else np.zeros((1, 1)), 0.05,
                np.array(grid_table(16)), 1)
        lo, hi = np.full(n, -1e6), np.full(n, 1e6)
        for code in codes:
            for sw in (np.empty(0), np.ones(16)):
                ext_residuals_jacobian(xt, sw, theta, np.eye(3), code, spec, True,
                                       np.empty(16), np.empty((n, 16)))
                lm_ext(xt, sw, theta, np.eye(3), code, spec, lo, hi, 1, 1e-3, 1e-6)
    xt = np.ascontiguousarray(rng.normal(size=(3, 16)))
    theta = np.zeros(11)
    theta[3:5] = 1.0
    for sw in (np.empty(0), np.ones(16)):  # the partial-view polish (shapelib.orthogonal)
        orthogonal3(xt, sw, theta, np.eye(3), True, np.empty(16), np.empty((11, 16)))
    u = rng.normal(size=(16, 3))
    harmonic_power(u / np.linalg.norm(u, axis=1)[:, None], np.ones((16, 3)), 8,
                   np.ones((9, 9)), np.zeros((3, 8)))
    idx = np.arange(16)
    distance_power_rows(u, u, idx, idx, np.ones(16), 1e-9, np.empty((6, 16)))
    distance_inverse_rows(u, u, idx, idx, np.ones(16), 1e-9, 0.05, np.empty(16))
    nb = np.arange(24).reshape(2, 12) % 16
    for d in (3, 2):  # a KD-tree's neighbour indices are intp (int64 here)
        plane_variance(np.ascontiguousarray(u[:, :d]), nb.astype(np.intp), np.empty(2))
    rim_gaps(np.ascontiguousarray(u), nb.astype(np.intp), np.empty(2), np.empty((2, 3)))
    return time.perf_counter() - t0
