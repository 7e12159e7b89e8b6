"""Scalar exp/log that LLVM can vectorise, and the log-sum-exp map built on them.

numba calls libm's scalar exp/log, which blocks vectorisation of the point loops; these are
written out instead: Cody-Waite reduction plus a degree-13 Taylor polynomial for exp, and the
atanh series on [sqrt(1/2), sqrt(2)) for log.  Both are within a few ulp of libm
(tests/shapelib/test_kernels.py checks them over their whole range).
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import HAVE_NUMBA, inline, jit

_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.4426950408889634
_SQRT2 = 1.4142135623730951
_MANT = 0x000FFFFFFFFFFFFF
_ONE_BITS = 0x3FF0000000000000

if HAVE_NUMBA:
    from llvmlite import ir
    from numba import types
    from numba.extending import intrinsic

    @intrinsic
    def _i64_as_f64(typingctx, v):  # type: ignore[no-untyped-def]
        def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
            return builder.bitcast(args[0], ir.DoubleType())
        return types.float64(types.int64), codegen

    @intrinsic
    def _f64_as_i64(typingctx, v):  # type: ignore[no-untyped-def]
        def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
            return builder.bitcast(args[0], ir.IntType(64))
        return types.int64(types.float64), codegen
else:  # pragma: no cover
    def _i64_as_f64(v):  # type: ignore[no-untyped-def,misc]
        return float(np.array([v], np.int64).view(np.float64)[0])

    def _f64_as_i64(v):  # type: ignore[no-untyped-def,misc]
        return int(np.array([v], np.float64).view(np.int64)[0])


@inline
def vexp(v):  # type: ignore[no-untyped-def]
    """``exp(v)`` for ``v`` clamped to [-708, 709] (so never 0 or inf)."""
    v = min(max(v, -708.0), 709.0)
    k = math.floor(v * _INV_LN2 + 0.5)
    r = (v - k * _LN2_HI) - k * _LN2_LO
    p = 1.0 + r * (1.0 + r * (0.5 + r * (1.0 / 6 + r * (1.0 / 24 + r * (
        1.0 / 120 + r * (1.0 / 720 + r * (1.0 / 5040 + r * (1.0 / 40320 + r * (
            1.0 / 362880 + r * (1.0 / 3628800 + r * (1.0 / 39916800 + r * (
                1.0 / 479001600 + r * (1.0 / 6227020800)))))))))))))
    return p * _i64_as_f64((np.int64(k) + 1023) << 52)


@inline
def vlog(v):  # type: ignore[no-untyped-def]
    """``log(v)`` for finite ``v > 0`` in the normal range."""
    b = _f64_as_i64(v)
    e = (b >> 52) - 1023
    m = _i64_as_f64((b & _MANT) | _ONE_BITS)  # mantissa in [1, 2)
    big = m > _SQRT2
    m = m * 0.5 if big else m
    e = e + 1 if big else e
    f = (m - 1.0) / (m + 1.0)
    f2 = f * f
    s = f2 * (2.0 / 3 + f2 * (2.0 / 5 + f2 * (2.0 / 7 + f2 * (2.0 / 9 + f2 * (
        2.0 / 11 + f2 * (2.0 / 13 + f2 * (2.0 / 15 + f2 * (2.0 / 17 + f2 * (
            2.0 / 19 + f2 * (2.0 / 21 + f2 * (2.0 / 23)))))))))))
    return e * _LN2_HI + (2.0 * f + f * s + e * _LN2_LO)


def _logaddexp(exp, log):  # type: ignore[no-untyped-def]
    @inline
    def lse(a, b):  # type: ignore[no-untyped-def]
        d = a - b
        ex = exp(-abs(d))
        inv = 1.0 / (1.0 + ex)
        return max(a, b) + log(1.0 + ex), (inv if d >= 0.0 else ex * inv)
    return lse


#: ``logaddexp(a, b) -> (log(e^a + e^b), w_a)``: the log-sum-exp and the weight
#: ``e^a / (e^a + e^b)``, its derivative with respect to ``a`` (``1 - w_a`` that for ``b``).
#: This one vectorises (for the plain EOFs' point loops); ``logaddexp_libm`` calls libm, which
#: is twice as fast where the loop does not vectorise anyway (atan2, foot searches).
logaddexp = _logaddexp(vexp, vlog)
logaddexp_libm = _logaddexp(math.exp, math.log)


@jit
def vexp_array(v, out):  # type: ignore[no-untyped-def]
    """:func:`vexp` over an array (for the tests)."""
    for i in range(v.shape[0]):
        out[i] = vexp(v[i])


@jit
def vlog_array(v, out):  # type: ignore[no-untyped-def]
    """:func:`vlog` over an array (for the tests)."""
    for i in range(v.shape[0]):
        out[i] = vlog(v[i])
