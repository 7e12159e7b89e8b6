"""Compiled (numba) kernels: residuals and Jacobians in one pass over the points.

The numpy implementations (:mod:`shapelib.eof`, :mod:`shapelib.orthogonal`, ...) build a dozen
(N,)-sized temporaries per evaluation and spend most of a small fit in numpy's per-call
overhead.  These kernels compute each point's residual and Jacobian row in registers and
either store them (for MINPACK) or fold them straight into the normal equations (for the
Marquardt loops, which run compiled as well).  The numpy path remains the reference and the
fallback, chosen with ``SHAPELIB_KERNELS=numpy`` or when numba is missing.

Modules: :mod:`._jit` (decorators, the switch), :mod:`.vecmath` (vectorisable exp/log),
:mod:`.pose` (rotations), :mod:`.eof_columns` (plain EOFs), :mod:`.spline_eof` and
:mod:`.contour` (extended EOFs, 2D orthogonal distance; entry points in :mod:`.extended`),
:mod:`.marquardt` (normal equations, the LM loop), :mod:`.orthogonal` (3D foot points),
:mod:`.descriptors` (harmonic power, distance sums, plane variance), :mod:`.rim` (the
rim's angular-gap test), :mod:`.warmup`.
"""

from __future__ import annotations

from ._jit import HAVE_NUMBA, KERNELS, enabled, state, use
from .descriptors import distance_inverse_rows, distance_power_rows, harmonic_power, plane_variance
from .eof_columns import EOF_CODES, costs, radial_distance, residuals_jacobian
from .extended import ORTHOGONAL, ext_residuals_jacobian
from .marquardt import ext_normal_equations, lm, lm_ext, lm_many, marquardt, normal_equations
from .orthogonal import orthogonal3
from .rim import rim_gaps
from .vecmath import vexp_array, vlog_array
from .warmup import warmup

__all__ = ["EOF_CODES", "HAVE_NUMBA", "KERNELS", "ORTHOGONAL", "costs", "distance_inverse_rows",
           "distance_power_rows", "enabled",
           "ext_normal_equations", "ext_residuals_jacobian", "harmonic_power", "lm", "lm_ext",
           "lm_many", "marquardt", "normal_equations", "orthogonal3", "plane_variance",
           "radial_distance", "residuals_jacobian", "rim_gaps", "state", "use", "vexp_array",
           "vlog_array", "warmup"]
