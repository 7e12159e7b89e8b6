"""Pose-invariant, multi-resolution shape signatures: the vectors the index stores.

A signature is a 1-D float32 vector of fixed length per *signature space*; plain Euclidean
distance between two signatures of one space is the shape distance (every offset and weight is
built into the vector and fixed by the space's version).  Signatures are invariant to rotation,
translation, point order and sampling density, and to scale by default (the sizes are kept
apart in :func:`scale_features`).

Levels (coarse to fine)
-----------------------
Each space's vector is a sequence of levels, each a leading part of the next
(``signature_spaces()[name]["levels"]`` gives their end offsets):

``coarse``
    The plain superquadric *shape*: rotation invariants of the closed-form solid moments of
    the fitted model (orders 2 and 4).  Invariants of the surface itself, not of its
    parameters, so two parameter sets that draw (nearly) the same surface -- axis swaps,
    permutations at equal exponents, the square/diamond pi/4 pair (see
    :mod:`shapelib.canonical`) -- get (nearly) the same components, with no frame choice.
    The coarse block of every space of one dimension is the same function, so a coarse query
    matches fine entries on their leading components (for extended models it is computed from
    the representative superquadric: same sizes, exponents the mean of the exponent functions).
``model`` (extended spaces only)
    The exponent functions resampled at fixed angles in the canonical frame and symmetrised
    over the frame's flip group, so fits with different numbers of control points compare.
``fine``
    The residual profile: how the data deviate from the fitted model -- quantiles of the log
    radial ratio ``log(|p| / r_model(p/|p|))`` and its mean and RMS per axis region (points are
    assigned to the model axis, ordered by size, that dominates ``|p_i| / a_i``).  It needs the
    data: :func:`attach_residuals` (or ``signature(..., points=...)``) computes it and stores it
    in ``result.metrics["residual_profile"]``; a bare parameter set has residual zero (the
    model *is* the surface).

Standardisation: every component is ``weight * (raw - offset) / spread`` with constants of the
space version (offsets and spreads of the coarse block are the mean and standard deviation over
random shapes -- semi-axes log-uniform over a 4:1 range, exponents uniform in [0.1, 1.9]; the
residual block is in units of ``RESIDUAL_UNIT`` of log radial ratio).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.special import gammaln

from .errors import InvalidParameterError
from .params import SuperquadricParams

# ----------------------------------------------------------------------------- constants

#: Quantile levels of the log radial ratio in the residual block.
RESIDUAL_QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)

#: Length of one signature unit in the residual block (log radial ratio): 5 % of the radius.
RESIDUAL_UNIT = 0.05


@dataclass(frozen=True)
class SignatureSpace:
    """A named, versioned signature space.

    Attributes
    ----------
    name : str
        E.g. ``"superquadric-3d-v1"``.
    version : int
    model : str
        ``"superquadric"``, ``"superellipse"`` or ``"extended"``.
    spatial_dim : int
    components : tuple of str
        One name per vector component.
    description : str
    levels : dict of str -> int
        End offset of each level (``coarse``, [``model``,] ``fine``).
    offset, spread, weight : (dim,) float
        Standardisation ``weight * (raw - offset) / spread``.
    """

    name: str
    version: int
    model: str
    spatial_dim: int
    components: tuple[str, ...]
    description: str
    levels: dict[str, int]
    offset: np.ndarray = field(repr=False)
    spread: np.ndarray = field(repr=False)
    weight: np.ndarray = field(repr=False)

    @property
    def dim(self) -> int:
        """Vector length."""
        return len(self.components)

    def public(self) -> dict[str, Any]:
        """The JSON-ready description listed by :func:`signature_spaces`."""
        return {"name": self.name, "dim": self.dim, "version": self.version,
                "model": self.model, "spatial_dim": self.spatial_dim,
                "components": list(self.components), "description": self.description,
                "levels": dict(self.levels)}


# ----------------------------------------------------------------------------- solid moments
def _moments_3d(a: np.ndarray, e: np.ndarray, orders: list[tuple[int, int, int]]
                ) -> np.ndarray:
    """``int x^p y^q z^r dV`` over a superellipsoid in its own frame (even p, q, r).

    Nested Dirichlet integrals: with ``al2 = 2/e2`` the x-y section of L^al2-radius ``s`` gives
    ``s^(p+q+2) G2``; the profile ``s^al1 + z^al1 <= 1`` (``al1 = 2/e1``) then gives a Beta
    integral.  ``V = M_000`` agrees with :func:`shapelib.superquadric.volume`.
    """
    al1, al2 = 2.0 / e[0], 2.0 / e[1]
    out = np.empty(len(orders))
    for k, (p, q, r) in enumerate(orders):
        lc2 = (gammaln((p + 1) / al2) + gammaln((q + 1) / al2) - 2 * np.log(al2)
               - gammaln(1 + (p + q + 2) / al2))
        lz = (gammaln((p + q + 2) / al1) + gammaln((r + 1) / al1) - 2 * np.log(al1)
              - gammaln(1 + (p + q + r + 3) / al1))
        out[k] = (8.0 * (p + q + 2) * np.exp(lc2 + lz)
                  * a[0] ** (p + 1) * a[1] ** (q + 1) * a[2] ** (r + 1))
    return out


def _moments_2d(a: np.ndarray, e: np.ndarray, orders: list[tuple[int, int]]) -> np.ndarray:
    """``int x^p y^q dA`` over a superellipse in its own frame (even p, q)."""
    al = 2.0 / e[0]
    out = np.empty(len(orders))
    for k, (p, q) in enumerate(orders):
        out[k] = 4.0 * np.exp(gammaln((p + 1) / al) + gammaln((q + 1) / al) - 2 * np.log(al)
                              - gammaln(1 + (p + q + 2) / al)) * a[0] ** (p + 1) * a[1] ** (q + 1)
    return out
