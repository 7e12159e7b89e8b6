"""Entry points of the extended-model kernels: residuals + Jacobian, normal equations.

``code`` is an EOF code of :data:`.eof_columns.EOF_CODES`, or :data:`ORTHOGONAL` (2D only:
the signed distance to the nearest curve point).  ``ext`` is the tuple ``(sme, smo, floor,
table, steps)``: the splines' maps (see :mod:`.spline_eof`; in 2D ``smo`` is unused), the
exponent floor (:data:`shapelib.extended.EPS_FLOOR`) and the foot search's grid table and
Newton steps (:func:`shapelib.contour.grid_table`, :mod:`shapelib.contour`).
"""

from __future__ import annotations

from ._jit import jit
from .contour import orthogonal2
from .eof_columns import apply_weights
from .spline_eof import _ext2, _ext3

ORTHOGONAL = 4


@jit
def _ext_columns(xt, theta, r0, code, ext, want, r, jc):  # type: ignore[no-untyped-def]
    sme, smo, floor, table, steps = ext
    if code == ORTHOGONAL:
        orthogonal2(xt, theta, sme, table, steps, want, floor, r, jc)
    elif xt.shape[0] == 3:
        _ext3(xt, theta, r0, code, sme, smo, want, floor, r, jc)
    else:
        _ext2(xt, theta, code, sme, want, floor, r, jc)


@jit
def ext_residuals_jacobian(xt, sw, theta, r0, code, ext, want, r_out, j_out):  # type: ignore[no-untyped-def]
    """Residuals (N,) into ``r_out`` and, when ``want``, the Jacobian (n, N) into ``j_out``
    (the transposed Jacobian, as :func:`.eof_columns.residuals_jacobian`)."""
    n_pts = xt.shape[1]
    n = theta.shape[0]
    if j_out.shape[0] != n or j_out.shape[1] != n_pts or r_out.shape[0] != n_pts:
        raise ValueError("ext_residuals_jacobian: r_out must be (N,) and j_out (n, N)")
    _ext_columns(xt, theta, r0, code, ext, want, r_out, j_out)
    apply_weights(sw, want, r_out, j_out)
