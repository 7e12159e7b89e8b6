"""Canonical parameters: one representative parameter set per superquadric surface.

Several parameter sets draw the same superellipsoid (superellipse).  :func:`canonical` maps any of
them to one representative by deterministic rules; :func:`select_min_volume` is the
minimum-volume choice among candidate fits that explain the data equally well (the method's
disambiguation, for the cases where the surfaces are only *nearly* the same).

Exact symmetries of the plain model (object frame ``p = R^T (x - t)``)
-----------------------------------------------------------------------
S1. Axis sign flips ``p_i -> -p_i``: always (``F`` depends on ``|p_i|``).  Only pairs of flips
    keep ``R`` proper, which is enough: with S1 every flip pattern is reachable.
S2. ``x <-> y`` (3D): ``(a1, a2) -> (a2, a1)`` with ``R -> R [[0,1,0],[1,0,0],[0,0,-1]]``;
    always, because ``F`` is symmetric in ``x/a1`` and ``y/a2``.  2D: a quarter turn,
    ``R -> R rot(pi/2)``.
S3. ``e1 == e2`` (3D): ``F = sum |p_i / a_i|^(2/e)``, so every permutation of the axes.
S4. Elliptic sections: ``e2 == 1`` and ``a1 == a2`` leaves any turn about z free (3D); an
    ellipsoid (``e1 == e2 == 1``) with two equal semi-axes has a free turn in their plane, and a
    sphere any rotation; a 2D circle any rotation.

An approximate one (S5, the pi/4 turn)
--------------------------------------
With ``a1 == a2`` the section of exponent ``e`` turned by pi/4 is close to the section of
exponent ``e' = 2 - e`` and semi-axes ``s a`` with ``s = 2^((e' - 1)/2)`` (the two agree exactly
on the axes of the original).  It is exact only at ``e = 1`` and in the limits ``e -> 0`` /
``e' -> 2`` (square and diamond); the method's example ``a1 = a2 = 1, e2 = 0.1`` versus
``a = sqrt(2), e2 = 1.9`` is the near-limit case.  Measured (RMS radial gap over the section,
relative to ``a``, with ``e'`` and ``s`` re-optimised; areas agree to 1e-4):

====  ======  ======  ======  ======  ======  ======  ======
e     0.1     0.2     0.3     0.5     0.7     0.9     1.0
====  ======  ======  ======  ======  ======  ======  ======
best  0.45 %  0.85 %  1.07 %  1.06 %  0.71 %  0.24 %  0
====  ======  ======  ======  ======  ======  ======  ======

(and symmetrically for ``e > 1``).  So at 1 % noise the pair is indistinguishable from data, and
because the areas agree to 1e-4 the minimum-volume rule cannot pick one robustly either: a
signature must therefore be continuous across the pair, which :mod:`shapelib.signature` gets by
describing the model *surface* rather than its parameters.  :func:`canonical` never applies S5
(it would change the surface); :func:`pi4_alternative` builds the other member for fitters that
want to polish both and call :func:`select_min_volume`.

Canonical rules (applied in this order; each leaves the surface unchanged)
--------------------------------------------------------------------------
1. Axis order.  3D: if ``|e1 - e2| <= CANON.eps_equal`` the axes are sorted so that
   ``a1 >= a2 >= a3`` (S3), otherwise only ``a1 >= a2`` (S2).  2D: ``a1 >= a2``.
2. Free turns (S4).  The free axis of a rotationally symmetric pair is set from the world frame:
   the first in-plane axis is the projection of the world axis least aligned with the symmetry
   axis.  A sphere (circle) gets ``R = I``.
3. Signs and ties.  3D: among ``R P`` for every remaining discrete symmetry ``P`` (proper
   signed permutations that keep the sizes, and keep z unless ``e1 == e2``: sign flips,
   the swap of equal axes, the quarter turns of a square section) the rotation maximising a
   fixed generic linear score ``sum(W * R)`` is kept.
   2D: the angle is reduced modulo pi (modulo pi/2 when ``a1 == a2``) into ``(-pi/2, pi/2]``
   (``(-pi/4, pi/4]``).
4. Exponents and translation are never changed.

Equalities are judged with the relative tolerances of :data:`CANON`.  ``canonical`` is
idempotent: its output depends only on the surface (up to those tolerances), never on which
member of the family came in.

Extended models (see :mod:`shapelib.extended`) carry exponent *functions*; the flips and swaps
above act on them as ``eta -> -eta`` (z flip), ``omega -> -omega`` (y flip),
``omega -> pi - omega`` (x flip) and ``omega -> pi/2 - omega`` (x <-> y): the spline phase
shifts and mirrors.  :func:`canonical` applies rules 1 and 3 to ``ExtendedParams`` over the
frame changes whose knots land on knots (so the control values are only re-indexed and the
surface is exactly the same): the z-flip pairs always, the half turn about z when the number
of longitude controls is even, the x-y swap when it is a multiple of 4.  Others would need a
resampled spline (a different surface) and are left alone; the signature is invariant anyway,
because :mod:`shapelib.signature` averages the sampled functions over the whole flip group.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import InvalidParameterError
from .params import SuperquadricParams
from .rotation import angle2d, rot2d
from .superquadric import volume


@dataclass(frozen=True)
class CanonicalTolerances:
    """Tolerances of the canonical form and of the minimum-volume choice.

    Attributes
    ----------
    size_equal : float
        Two semi-axes are equal when they differ by at most this fraction of the larger.
    eps_equal : float
        Two exponents (or an exponent and 1) are equal when they differ by at most this.
    eof_rel : float
        Candidate fits whose EOF is within this fraction of the best are "equally good" for
        :func:`select_min_volume` (2 %: the spread of EOF between the S5 pair at 1 % noise).
    """

    size_equal: float = 1e-6
    eps_equal: float = 1e-6
    eof_rel: float = 0.02


CANON = CanonicalTolerances()

_SWAP_XY = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def _eq(a: float, b: float, rel: float) -> bool:
    return abs(a - b) <= rel * max(abs(a), abs(b))


def _is_extended(params: Any) -> bool:
    if isinstance(params, SuperquadricParams):
        return False
    return hasattr(params, "controls") or hasattr(params, "controls_eta")


def canonical(params: Any) -> Any:
    """The canonical representative of a model's parameter family.

    Parameters
    ----------
    params : SuperquadricParams or ExtendedParams

    Returns
    -------
    Same type as ``params``, drawing the same surface (see the module docstring for the rules).
    """
    if isinstance(params, SuperquadricParams):
        return _canonical_3d(params) if params.dim == 3 else _canonical_2d(params)
    if _is_extended(params):
        return _canonical_extended(params)
    raise InvalidParameterError(
        f"params must be SuperquadricParams or ExtendedParams, got {type(params).__name__}")


def _canonical_2d(p: SuperquadricParams) -> SuperquadricParams:
    a = p.size.copy()
    phi = angle2d(p.rotation)
    if a[1] > a[0] and not _eq(a[0], a[1], CANON.size_equal):
        a = a[::-1].copy()
        phi += np.pi / 2
    square = _eq(a[0], a[1], CANON.size_equal)
    if square:
        a[:] = a.max()  # exact equality so a second pass takes the same branch
    circle = square and abs(p.eps[0] - 1.0) <= CANON.eps_equal
    period = np.pi / 2 if square else np.pi
    phi = 0.0 if circle else _reduce(phi, period)
    return SuperquadricParams(size=a, eps=p.eps, rotation=rot2d(phi), translation=p.translation)


def _reduce(phi: float, period: float) -> float:
    """``phi`` modulo ``period`` into ``(-period/2, period/2]``."""
    r = float(np.mod(phi + period / 2, period)) - period / 2
    if r <= -period / 2 + 1e-12:
        r += period
    return r


def _canonical_3d(p: SuperquadricParams) -> SuperquadricParams:
    a = p.size.copy()
    e = p.eps.copy()
    rot = p.rotation.copy()
    tol_a = CANON.size_equal
    if abs(e[0] - e[1]) <= CANON.eps_equal:
        # S3: any permutation; stable sort, larger first (ties keep their order)
        order = sorted(range(3), key=lambda i: -a[i])
        rot = rot[:, order]
        a = a[order]
        if np.linalg.det(rot) < 0:
            rot[:, 2] = -rot[:, 2]
    elif a[1] > a[0] and not _eq(a[0], a[1], tol_a):
        rot = rot @ _SWAP_XY
        a = a[[1, 0, 2]]
    # snap near-equal sizes so later passes take the same branches
    for i, j in ((0, 1), (1, 2), (0, 2)):
        if _eq(a[i], a[j], tol_a):
            a[i] = a[j] = max(a[i], a[j])
    ell_xy = abs(e[1] - 1.0) <= CANON.eps_equal and a[0] == a[1]
    ellipsoid = abs(e[0] - 1.0) <= CANON.eps_equal and abs(e[1] - 1.0) <= CANON.eps_equal
    if ellipsoid and a[0] == a[1] == a[2]:
        return SuperquadricParams(size=a, eps=e, rotation=np.eye(3), translation=p.translation)
    if ell_xy:
        rot = _fix_turn(rot, axis=2)
    elif ellipsoid and a[1] == a[2]:
        rot = _fix_turn(rot, axis=0)
    elif ellipsoid and a[0] == a[2]:
        rot = _fix_turn(rot, axis=1)
    rot = _fix_signs(rot, a, e)
    return SuperquadricParams(size=a, eps=e, rotation=rot, translation=p.translation)


def _fix_turn(rot: np.ndarray, axis: int) -> np.ndarray:
    """Fix the free turn about column ``axis`` of ``rot`` from the world frame."""
    k = rot[:, axis]
    w = np.zeros(3)
    w[int(np.argmin(np.abs(k)))] = 1.0
    u = w - (w @ k) * k
    u /= np.linalg.norm(u)
    v = np.cross(k, u)
    out = np.empty((3, 3))
    i, j = [c for c in range(3) if c != axis]
    out[:, axis], out[:, i], out[:, j] = k, u, v
    if np.linalg.det(out) < 0:
        out[:, j] = -out[:, j]
    return out


#: The 24 proper signed permutation matrices (the rotation group of the cube).
def _signed_perms() -> list[np.ndarray]:
    import itertools

    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            m = np.zeros((3, 3))
            m[list(perm), [0, 1, 2]] = signs
            if np.linalg.det(m) > 0:
                out.append(m)
    return out


_SIGNED_PERMS = _signed_perms()
#: A fixed generic weight; the canonical rotation maximises ``sum(_SCORE * R)`` over the
#: discrete symmetry group (ties have measure zero).
_SCORE = np.array([[9.0, 8.1, 7.3], [6.2, 5.7, 4.4], [3.9, 2.6, 1.5]])


def _fix_signs(rot: np.ndarray, a: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Pick one rotation among ``rot @ P`` for the discrete symmetries P of the shape.

    P (a signed permutation with det +1, object frame) is a symmetry when it maps equal sizes
    to equal sizes and moves z only if ``e1 == e2``.  Every such choice draws the same
    surface; the one maximising a fixed generic linear score of the matrix is kept, so the
    result depends only on the set (the surface), not on the member that came in.
    """
    free_z = abs(e[0] - e[1]) <= CANON.eps_equal
    best, best_score = rot, -np.inf
    for m in _SIGNED_PERMS:
        src = np.argmax(np.abs(m), axis=0)  # new axis j takes old axis src[j]
        if not np.array_equal(a[src], a):
            continue
        if not free_z and src[2] != 2:
            continue
        cand = rot @ m
        score = float(np.sum(_SCORE * cand))
        if score > best_score + 1e-12:
            best, best_score = cand, score
    return best


_PLANE_TURNS = [np.array(m, float) for m in ([[1, 0], [0, 1]], [[0, -1], [1, 0]],
                                               [[-1, 0], [0, -1]], [[0, 1], [-1, 0]])]


def _knot_index(angle: np.ndarray, p: int) -> np.ndarray | None:
    """Indices of the periodic knots ``-pi + 2 pi k / p`` at ``angle``, or None if off-knot."""
    step = 2.0 * np.pi / p
    k = (np.asarray(angle) + np.pi) / step
    r = np.round(k)
    if np.any(np.abs(k - r) > 1e-7):
        return None
    return np.mod(r.astype(int), p)


def _transform_extended(p: Any, m: np.ndarray) -> Any | None:
    """The same extended surface in the object frame turned by ``m`` (a signed permutation).

    New object coordinates are ``m^T p``; the exponent functions are re-indexed so that each
    new knot takes the old control value at the same direction.  Returns None when the new
    knots do not land on old knots (the spline would have to be resampled, which changes the
    surface).
    """
    src = np.argmax(np.abs(m), axis=0)
    size = np.asarray(p.size)[src]
    if p.dim == 2:
        c = np.asarray(p.controls)
        n = len(c)
        th = -np.pi + 2.0 * np.pi * np.arange(n) / n
        u = np.stack([np.cos(th), np.sin(th)], axis=1) @ m.T
        idx = _knot_index(np.arctan2(u[:, 1], u[:, 0]), n)
        if idx is None:
            return None
        return p.replace(size=size, controls=c[idx], rotation=p.rotation @ m)
    co, ce = np.asarray(p.controls_omega), np.asarray(p.controls_eta)
    n = len(co)
    om = -np.pi + 2.0 * np.pi * np.arange(n) / n
    u = np.stack([np.cos(om), np.sin(om), np.zeros(n)], axis=1) @ m.T
    idx = _knot_index(np.arctan2(u[:, 1], u[:, 0]), n)
    if idx is None:
        return None
    ce_new = ce[::-1] if m[2, 2] < 0 else ce  # eta -> -eta: the clamped knots are symmetric
    return p.replace(size=size, controls_omega=co[idx], controls_eta=ce_new,
                     rotation=p.rotation @ m)


def _canonical_extended(p: Any) -> Any:
    """Rules 1 and 3 for extended models, over the symmetries their splines represent exactly.

    The candidates are the frame changes that keep z (``f`` and ``g`` play different roles, so
    the permutations of S3 never apply) and map the longitude knots onto knots: the z-flip
    pairs always; the x-y swap and the half turn when the number of longitude controls allows
    it (a multiple of 4, resp. 2).  Among them ``a1 >= a2`` is preferred, then the rotation
    with the highest fixed score (as in rule 3).
    """
    mats = _PLANE_TURNS if p.dim == 2 else [m for m in _SIGNED_PERMS
                                          if abs(m[2, 2]) == 1.0]
    score = _SCORE[: p.dim, : p.dim]
    best, best_key = p, None
    for m in mats:
        cand = _transform_extended(p, m)
        if cand is None:
            continue
        a = cand.size
        bad_order = bool(a[1] > a[0] and not _eq(a[0], a[1], CANON.size_equal))
        key = (bad_order, -round(float(np.sum(score * cand.rotation)), 12))
        if best_key is None or key < best_key:
            best, best_key = cand, key
    return best


def pi4_alternative(params: SuperquadricParams) -> SuperquadricParams | None:
    """The approximately equal model turned by pi/4 (rule S5), or None where it does not apply.

    Applies when the section is square-symmetric (``a1`` and ``a2`` within 5 %): section
    exponent ``e' = 2 - e`` (3D: the longitude exponent ``e2``), turned by pi/4 about z, with
    ``a1, a2`` scaled so that the section's area is unchanged (close to ``2^((e' - 1)/2)``, the
    factor that matches the two on the original's axes).  A starting point for a polish, not
    an exact equivalent (see the module docstring for the gap).
    """
    a = params.size
    if not _eq(a[0], a[1], 0.05):
        return None
    k = 1 if params.dim == 3 else 0
    e_new = float(np.clip(2.0 - params.eps[k], 0.1, 1.9))
    e_old = float(params.eps[k])
    s = float(np.exp(0.5 * (_log_section_area(e_old) - _log_section_area(e_new))))
    eps = params.eps.copy()
    eps[k] = e_new
    size = a.copy()
    size[:2] *= s
    if params.dim == 3:
        c = np.sqrt(0.5)
        turn = np.array([[c, -c, 0.0], [c, c, 0.0], [0.0, 0.0, 1.0]])
    else:
        turn = rot2d(np.pi / 4)
    return SuperquadricParams(size=size, eps=eps, rotation=params.rotation @ turn,
                              translation=params.translation)


def _log_section_area(e: float) -> float:
    """log area of the unit superellipse ``|x|^(2/e) + |y|^(2/e) <= 1``."""
    from scipy.special import gammaln

    return float(np.log(4.0) + 2 * gammaln(1 + e / 2) - gammaln(1 + e))


def select_min_volume(candidates: Sequence[SuperquadricParams], eofs: Sequence[float],
                      rel_tol: float | None = None) -> int:
    """Index of the minimum-volume candidate among those that fit equally well.

    Parameters
    ----------
    candidates : sequence of SuperquadricParams
        Fits of the same data (e.g. the polished multi-start solutions).
    eofs : sequence of float
        Their errors of fit (lower is better), same length.
    rel_tol : float, optional
        Candidates with ``eof <= min(eofs) * (1 + rel_tol)`` are equally good; default
        ``CANON.eof_rel``.  Ties in volume go to the lower EOF, then the lower index.
    """
    if len(candidates) != len(eofs) or not len(candidates):
        raise InvalidParameterError(
            f"candidates and eofs must be non-empty and of equal length, got {len(candidates)} "
            f"and {len(eofs)}")
    tol = CANON.eof_rel if rel_tol is None else float(rel_tol)
    if tol < 0:
        raise InvalidParameterError(f"rel_tol must be >= 0, got {rel_tol}")
    e = np.asarray(eofs, float)
    best = float(np.min(e))
    ok = [i for i in range(len(e)) if e[i] <= best * (1.0 + tol) + 1e-300]
    return min(ok, key=lambda i: (volume(candidates[i]), e[i], i))


__all__ = ["CANON", "CanonicalTolerances", "canonical", "pi4_alternative", "select_min_volume"]
