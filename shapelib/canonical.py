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

(and symmetrically for ``e > 1``; :func:`pi4_gap` gives the gap of the exact partner
``e' = 2 - e``, area-matched: 0.66 % at 0.1, at most 1.14 %).  So at 1 % noise the pair is
indistinguishable from data, and because the areas agree to 1e-4 the minimum volume alone
cannot pick one either; :func:`select_min_volume` breaks the tie by the smaller bounding box
(the square's).  A signature must be continuous across the pair, which
:mod:`shapelib.signature` gets by describing the model *surface* rather than its parameters.

Noise
-----
Called with ``noise`` (the data's residual level as a fraction of the largest semi-axis;
``FitResult.canonical`` passes ``rms_radial / max(size)``), equalities are judged within the
noise (:data:`CANON`: sizes within ``noise``, exponents within ``2.885 noise``), and S5 is
applied: a square section whose exponent is above 1 and whose pi/4 gap is below the noise is
replaced by its partner of exponent ``2 - e`` (the square-ish member).  Without ``noise`` the
floors of :data:`CANON` (1e-6) apply and S5 never does: the output draws exactly the input's
surface.

Canonical rules (applied in this order)
---------------------------------------
0. S5 (with ``noise`` only), as above.
1. Axis order.  3D: if ``|e1 - e2| <= tol_eps`` the axes are sorted so that
   ``a1 >= a2 >= a3`` (S3), otherwise only ``a1 >= a2`` (S2).  2D: ``a1 >= a2``.  Sizes
   within ``tol_size`` of each other (chained: a class) are not ordered by value: their
   order follows from rule 3, so the result moves continuously as two sizes cross.
2. Free turns (S4).  The free axis of a rotationally symmetric pair (exponent within
   ``tol_eps`` of 1, sizes of one class) is set from the world frame: the first in-plane axis
   is the projection of the world axis least aligned with the symmetry axis.  A sphere
   (circle) gets ``R = I`` and its sizes in decreasing order.
3. Signs and ties.  3D: among ``R P`` for every remaining frame change ``P`` (proper signed
   permutations that keep the size classes in order, and keep z unless ``e1 == e2``: sign
   flips, swaps within a class, the quarter turns of a square section) the rotation
   maximising a fixed generic linear score ``sum(W * R)`` is kept.  2D: the angle is reduced
   modulo pi into ``(-pi/2, pi/2]``; for a square section (one class) modulo pi/2 into
   ``(-pi/4, pi/4]``, a quarter turn swapping the sizes.
4. Exponents and translation are never changed (but by S5).

Sizes are never snapped, so rules 1-4 draw exactly the input surface whatever the
tolerances.  ``canonical`` is idempotent for a given ``noise``: its output depends only on
the surface (up to the tolerances), never on which member of the family came in.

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

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from .defaults import CANON, CanonicalTolerances
from .errors import InvalidParameterError
from .params import SuperquadricParams
from .rotation import angle2d, rot2d
from .superquadric import radial_distance, volume

_SWAP_XY = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


@dataclass(frozen=True)
class _Tol:
    """Tolerances of one call: sizes (relative), exponents (absolute), pi/4 gap (relative)."""

    size: float
    eps: float
    pi4: float


def _tolerances(noise: float | None) -> _Tol:
    if noise is None:
        return _Tol(CANON.size_equal, CANON.eps_equal, 0.0)
    n = float(noise)
    if not np.isfinite(n) or n < 0:
        raise InvalidParameterError(f"noise must be a finite number >= 0, got {noise!r}")
    return _Tol(max(CANON.size_equal, CANON.noise_size * n),
                max(CANON.eps_equal, CANON.noise_eps * n), CANON.noise_pi4 * n)


def _eq(a: float, b: float, rel: float) -> bool:
    return abs(a - b) <= rel * max(abs(a), abs(b))


def _is_extended(params: Any) -> bool:
    if isinstance(params, SuperquadricParams):
        return False
    return hasattr(params, "controls") or hasattr(params, "controls_eta")


def relative_noise(params: SuperquadricParams, points: Any) -> float:
    """The residual level of data about a model: RMS radial distance / largest semi-axis.

    The ``noise`` that :func:`canonical` and :func:`select_min_volume` take (dimensionless).

    Parameters
    ----------
    params : SuperquadricParams
    points : (N, d) array_like
        Points in the same frame as ``params``.
    """
    d = radial_distance(params, np.asarray(points, float))
    return float(np.sqrt(np.mean(d * d)) / np.max(params.size))


def canonical(params: Any, *, noise: float | None = None) -> Any:
    """The canonical representative of a model's parameter family.

    Parameters
    ----------
    params : SuperquadricParams or ExtendedParams
    noise : float, optional
        The data's residual level as a fraction of the largest semi-axis (e.g.
        ``rms_radial / max(size)``, see :func:`relative_noise`; ``FitResult.canonical`` passes
        it).  Equalities of sizes and exponents are then judged within that noise
        (:data:`CANON`), and the diamond-ish member of a pi/4 pair whose gap is below it is
        replaced by the square-ish one.  Default: no noise (the floors of :data:`CANON`, no
        pi/4 replacement: the output draws exactly the same surface).

    Returns
    -------
    Same type as ``params``, drawing the same surface, or with ``noise`` one within the noise
    (see the module docstring for the rules).
    """
    tol = _tolerances(noise)
    if isinstance(params, SuperquadricParams):
        return _canonical_3d(params, tol) if params.dim == 3 else _canonical_2d(params, tol)
    if _is_extended(params):
        return _canonical_extended(params, tol)
    raise InvalidParameterError(
        f"params must be SuperquadricParams or ExtendedParams, got {type(params).__name__}")


def _canonical_2d(p: SuperquadricParams, tol: _Tol) -> SuperquadricParams:
    c = _rules_2d(p, tol)
    return _rules_2d(_pi4_turn(c), tol) if _use_pi4(c, tol) else c


def _rules_2d(p: SuperquadricParams, tol: _Tol) -> SuperquadricParams:
    a = p.size.copy()
    e = float(p.eps[0])
    phi = angle2d(p.rotation)
    square = _eq(a[0], a[1], tol.size)
    if square and abs(e - 1.0) <= tol.eps:  # circle
        return SuperquadricParams(size=np.sort(a)[::-1].copy(), eps=p.eps, rotation=np.eye(2),
                                  translation=p.translation)
    if square:
        # S2: (a1, a2, phi) and (a2, a1, phi + pi/2) are the same curve; the member whose
        # angle is in (-pi/4, pi/4] is kept, the sizes in whichever order that gives, so the
        # result moves continuously as a1 and a2 cross.
        red = _reduce(phi, np.pi / 2)
        if int(round((phi - red) / (np.pi / 2))) % 2:
            a = a[::-1].copy()
        phi = red
    else:
        if a[1] > a[0]:
            a = a[::-1].copy()
            phi += np.pi / 2
        phi = _reduce(phi, np.pi)
    return SuperquadricParams(size=a, eps=p.eps, rotation=rot2d(phi), translation=p.translation)


def _reduce(phi: float, period: float) -> float:
    """``phi`` modulo ``period`` into ``(-period/2, period/2]``."""
    r = float(np.mod(phi + period / 2, period)) - period / 2
    if r <= -period / 2 + 1e-12:
        r += period
    return r


def _size_classes(a: np.ndarray, movable: Sequence[int], rel: float, absolute: bool = False
                  ) -> np.ndarray:
    """Rank of each axis's size class (0: the largest); -1 for axes that cannot move.

    Classes are chains of sizes within ``rel`` of their neighbour in size order (single
    linkage), so they depend only on the set of sizes, not on their order.  ``absolute``:
    within ``rel`` as a difference (exponents).
    """
    out = np.full(len(a), -1)
    idx = sorted(movable, key=lambda i: -a[i])
    rank = 0
    out[idx[0]] = 0
    for prev, cur in itertools.pairwise(idx):
        near = abs(a[prev] - a[cur]) <= rel if absolute else _eq(a[prev], a[cur], rel)
        if not near:
            rank += 1
        out[cur] = rank
    return out


def _canonical_3d(p: SuperquadricParams, tol: _Tol) -> SuperquadricParams:
    # S5 after the axis order: with e1 == e2 the square pair may reach x-y only then
    c = _rules_3d(p, tol)
    return _rules_3d(_pi4_turn(c), tol) if _use_pi4(c, tol) else c


def _rules_3d(p: SuperquadricParams, tol: _Tol) -> SuperquadricParams:
    a, e, rot = p.size.copy(), p.eps.copy(), p.rotation.copy()
    # e1, e2 and 1 in classes (chained, as the sizes), so that "e1 == e2" and "e2 == 1"
    # imply "e1 == 1" however the tolerance falls
    ecls = _size_classes(np.array([e[0], e[1], 1.0]), (0, 1, 2), tol.eps, absolute=True)
    free_z = ecls[0] == ecls[1]  # S3: every permutation of the axes
    movable = (0, 1, 2) if free_z else (0, 1)
    ell_sec = ecls[1] == ecls[2]
    ellipsoid = ell_sec and ecls[0] == ecls[2]
    cls = _size_classes(a, movable, tol.size)
    if ellipsoid and cls.max() == 0:  # sphere
        return SuperquadricParams(size=np.sort(a)[::-1].copy(), eps=e, rotation=np.eye(3),
                                  translation=p.translation)
    # order the classes first: which pair is free to turn is read off the ordered frame
    rot, a = _pick_frame(rot, a, cls, free_z)
    cls = _size_classes(a, movable, tol.size)
    if ell_sec and cls[0] == cls[1]:
        axis = 2
    elif ellipsoid and len(set(cls.tolist())) == 2:
        axis = [i for i in range(3) if np.count_nonzero(cls == cls[i]) == 1][0]
    else:
        return SuperquadricParams(size=a, eps=e, rotation=rot, translation=p.translation)
    rot, a = _pick_frame(_fix_turn(rot, axis=axis), a, cls, free_z)
    # the free turn re-assigned the pair's axes from the world frame, so which of its sizes
    # goes first is free too: the larger, as a second pass would find
    pair = [i for i in range(3) if i != axis]
    a[pair] = np.sort(a[pair])[::-1]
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


def _pick_frame(rot: np.ndarray, a: np.ndarray, cls: np.ndarray, free_z: bool
                ) -> tuple[np.ndarray, np.ndarray]:
    """Pick one (rotation, sizes) among ``(rot @ P, a[src(P)])`` over the frame changes P.

    P (a signed permutation with det +1, object frame; new axis j takes old axis src[j])
    draws the same surface when it moves z only if ``e1 == e2``.  Kept are the P that sort
    the size classes (larger first); among those the one maximising a fixed generic linear
    score of the rotation, so the result depends only on the surface, not on the member that
    came in, and the order of sizes within a class follows the rotation (continuous as they
    cross) rather than their values.
    """
    best, best_a, best_score = rot, a, -np.inf
    for m in _SIGNED_PERMS:
        src = np.argmax(np.abs(m), axis=0)
        if not free_z and src[2] != 2:
            continue
        ranks = cls[src] if free_z else cls[src[:2]]
        if np.any(np.diff(ranks) < 0):
            continue
        cand = rot @ m
        score = float(np.sum(_SCORE * cand))
        if score > best_score + 1e-12:
            best, best_a, best_score = cand, a[src], score
    return best, best_a.copy()


_PLANE_TURNS = [np.array(m, float) for m in ([[1, 0], [0, 1]], [[0, -1], [1, 0]],
                                               [[-1, 0], [0, -1]], [[0, 1], [-1, 0]])]


def _knot_index(angle: np.ndarray, p: int) -> np.ndarray | None:
    """Indices of the periodic knots ``-pi + 2 pi k / p`` at ``angle``, or None if off-knot.

    A single control value is a constant function: every angle maps onto it."""
    if p == 1:
        return np.zeros(np.shape(angle), dtype=int)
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


def _canonical_extended(p: Any, tol: _Tol) -> Any:
    """Rules 1 and 3 for extended models, over the symmetries their splines represent exactly.

    The candidates are the frame changes that keep z (``f`` and ``g`` play different roles, so
    the permutations of S3 never apply) and map the longitude knots onto knots: the z-flip
    pairs always; the x-y swap and the half turn when the number of longitude controls allows
    it (a multiple of 4, resp. 2).  Among them ``a1 >= a2`` is preferred (sizes equal within
    the tolerance leave it to the score), then the rotation with the highest fixed score (as
    in rule 3).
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
        bad_order = bool(a[1] > a[0] and not _eq(a[0], a[1], tol.size))
        key = (bad_order, -round(float(np.sum(score * cand.rotation)), 12))
        if best_key is None or key < best_key:
            best, best_key = cand, key
    return best


# ----------------------------------------------------------------------------- the pi/4 pair
#: Angles over one octant (both members of the pair are square-symmetric) for the pair's gap.
_GAP_ANGLES = (np.arange(256) + 0.5) * (np.pi / 4) / 256


def _log_radius_unit(e: float, t: np.ndarray) -> np.ndarray:
    """log radius of the unit superellipse of exponent ``e`` along angles ``t``."""
    with np.errstate(divide="ignore"):
        return -0.5 * e * np.logaddexp((2.0 / e) * np.log(np.abs(np.cos(t))),
                                       (2.0 / e) * np.log(np.abs(np.sin(t))))


@lru_cache(maxsize=4096)
def _pi4_gap_cached(e: float) -> float:
    e_alt = float(np.clip(2.0 - e, 0.1, 1.9))
    ls = 0.5 * (_log_section_area(e) - _log_section_area(e_alt))
    d = (_log_radius_unit(e, _GAP_ANGLES) - ls
         - _log_radius_unit(e_alt, _GAP_ANGLES - np.pi / 4))
    return float(np.sqrt(np.mean(d * d)))


def pi4_gap(e: float) -> float:
    """RMS radial gap (relative, over the angle) between a square section of exponent ``e``
    and its pi/4 partner of :func:`pi4_alternative` (exponent ``2 - e``, area-matched).

    0 at ``e = 1``, 0.66 % at 0.1 and 1.9, at most 1.14 % (``e = 0.3`` and 1.7); symmetric
    about 1.
    """
    return _pi4_gap_cached(round(float(e), 12))


def _use_pi4(p: SuperquadricParams, tol: _Tol) -> bool:
    """True when ``p`` is the diamond-ish member of a pi/4 pair closer than the noise."""
    e = float(p.eps[-1])
    return (tol.pi4 > 0.0 and _eq(p.size[0], p.size[1], tol.size) and e > 1.0 + tol.eps
            and pi4_gap(e) <= tol.pi4)


def _pi4_turn(params: SuperquadricParams) -> SuperquadricParams:
    """The pi/4 partner of ``params`` (no check that the section is square)."""
    k = 1 if params.dim == 3 else 0
    e_old = float(params.eps[k])
    e_new = float(np.clip(2.0 - e_old, 0.1, 1.9))
    s = float(np.exp(0.5 * (_log_section_area(e_old) - _log_section_area(e_new))))
    eps = params.eps.copy()
    eps[k] = e_new
    size = params.size.copy()
    size[:2] *= s
    if params.dim == 3:
        c = np.sqrt(0.5)
        turn = np.array([[c, -c, 0.0], [c, c, 0.0], [0.0, 0.0, 1.0]])
    else:
        turn = rot2d(np.pi / 4)
    return SuperquadricParams(size=size, eps=eps, rotation=params.rotation @ turn,
                              translation=params.translation)


def pi4_alternative(params: SuperquadricParams) -> SuperquadricParams | None:
    """The approximately equal model turned by pi/4 (rule S5), or None where it does not apply.

    Applies when the section is square-symmetric (``a1`` and ``a2`` within 5 %): section
    exponent ``e' = 2 - e`` (3D: the longitude exponent ``e2``), turned by pi/4 about z, with
    ``a1, a2`` scaled so that the section's area is unchanged (close to ``2^((e' - 1)/2)``, the
    factor that matches the two on the original's axes).  A starting point for a polish, not
    an exact equivalent (see the module docstring for the gap).
    """
    if not _eq(params.size[0], params.size[1], 0.05):
        return None
    return _pi4_turn(params)


def _log_section_area(e: float) -> float:
    """log area of the unit superellipse ``|x|^(2/e) + |y|^(2/e) <= 1``."""
    from scipy.special import gammaln

    return float(np.log(4.0) + 2 * gammaln(1 + e / 2) - gammaln(1 + e))


def select_min_volume(candidates: Sequence[SuperquadricParams], eofs: Sequence[float],
                      rel_tol: float | None = None, *, noise: float | None = None) -> int:
    """Index of the minimum-volume candidate among those that fit equally well.

    Parameters
    ----------
    candidates : sequence of SuperquadricParams
        Fits of the same data (e.g. the polished multi-start solutions), all in one frame.
    eofs : sequence of float
        Their errors of fit (lower is better), same length.
    rel_tol : float, optional
        Candidates with ``eof <= min(eofs) * (1 + rel_tol)`` are equally good; default
        ``CANON.eof_rel``.
    noise : float, optional
        The data's residual level as a fraction of the largest semi-axis (e.g.
        :func:`relative_noise` of the best candidate on the points).  Volumes within
        ``max(CANON.volume_rel, CANON.noise_volume * dim * noise)`` of the smallest count as
        equal; default the floor ``CANON.volume_rel``.

    Returns
    -------
    int
        Among the equally good candidates, those of (equally) smallest volume; of these the
        one with the smallest bounding box ``prod(size)`` (of the pi/4 pair, whose volumes
        agree to 1e-4, the square-ish member: its box is half the diamond's), then the lower
        EOF, then the lower index.  The answer does not depend on the candidates' order
        (up to exact ties).
    """
    if len(candidates) != len(eofs) or not len(candidates):
        raise InvalidParameterError(
            f"candidates and eofs must be non-empty and of equal length, got {len(candidates)} "
            f"and {len(eofs)}")
    tol = CANON.eof_rel if rel_tol is None else float(rel_tol)
    if not tol >= 0:
        raise InvalidParameterError(f"rel_tol must be >= 0, got {rel_tol}")
    vol_tol = CANON.volume_rel
    if noise is not None:
        n = float(noise)
        if not np.isfinite(n) or n < 0:
            raise InvalidParameterError(f"noise must be a finite number >= 0, got {noise!r}")
        vol_tol = max(vol_tol, CANON.noise_volume * candidates[0].dim * n)
    e = np.asarray(eofs, float)
    if not np.all(np.isfinite(e)):
        raise InvalidParameterError("eofs must be finite")
    best = float(np.min(e))
    ok = [i for i in range(len(e)) if e[i] <= best * (1.0 + tol) + 1e-300]
    vols = {i: volume(candidates[i]) for i in ok}
    v_min = min(vols.values())
    small = [i for i in ok if vols[i] <= v_min * (1.0 + vol_tol)]
    return min(small, key=lambda i: (float(np.prod(candidates[i].size)), e[i], i))


__all__ = ["CANON", "CanonicalTolerances", "canonical", "pi4_alternative", "pi4_gap",
           "relative_noise", "select_min_volume"]
