"""Multi-part decomposition (:func:`shapelib.decompose`): a shape as a set of superquadrics.

The number of parts is chosen by the data.  The algorithm (greedy splitting with
reassignment and merging, in the manner of k-means over surfaces):

1. Fit one model to every point (:func:`shapelib.fit`).
2. Take the worst-explained part (largest sum of squared radial errors) that is big enough to
   split (``2 * min_points``) and not already known not to split.  Candidate splits: at its
   worst concavity (:func:`shapelib.segment.find_split`, the method's own split rule); the
   largest connected group of its badly explained points (farther than the criterion's
   ``tau``, linked within a few point spacings: a limb the part does not cover) against the
   rest; 2-means in space started along its principal axis.  Each half is fitted.
3. Keep the first candidate (in the order of a cheap fit's criterion, see "Cost") whose
   criterion (below) is lower than the current one, else mark the part final.  After an
   accepted split, one round of reassignment between the two halves (each point to the half
   whose surface is nearest, radial distance; both refitted), kept when the criterion is no
   worse.
4. Merge parts while that lowers the criterion: part ``j``'s points given to part ``i`` as
   fitted (chosen without a refit, then kept only if the refitted union still lowers it).
   This removes duplicates:
   each half of one superquadric determines the whole of it, so both halves can fit the
   same model.  Back to 2 until ``max_parts`` or no part splits.
5. At the end, up to ``reassign_rounds`` rounds over every part: every point to the part
   whose surface is nearest, parts left with fewer than ``min_points`` dropped (their points
   go to the next nearest), the parts whose points changed refitted; kept when the criterion
   is no worse; then step 4 once more.

The final 3D parts are refitted ending in the orthogonal point-to-surface distance with the
rim prior (``finish="orthogonal"``, :func:`shapelib.fit`): a part's points are a partial view
of its superquadric, where the EOF's optimum is biased outwards, and the prior (the centre on
the plane of the part's open edge, kept only when it does not fit the points significantly
worse) bounds the extent the points leave open.  Measured on 40 PSB train models
(``tests/bench/diag_decompose.py --n 40``): parts ending in EOF3 left their surface hanging
off the data (model-to-cloud half of the two-sided distance 0.026 of the box diagonal, twice
the cloud-to-surface half; median distance 0.0201), the orthogonal finish 0.0173.  The search
keeps the EOF finish: with the rim prior there, a junction (no view's rim) mirrored a
snowman's sphere about its neck and 20% strays made a part of their own; without the prior
the orthogonal finish let parts hang further (median 0.0221).

The search fits parts without the fit's robust (EM) stage: a part's fit must explain all of
its points, and the EM stage would discard the points of a neighbouring part as strays and
hide the need for a split (measured: the first split of a 4-limbed shape fitted 27% of a
half).  Robustness to strays comes instead from points in sparse neighbourhoods
(:func:`shapelib.fit_noise.sparse_points`, the fit's own stray test, applied to the whole
cloud when more than ``TOL.sparse_fraction`` of it is sparse and ``robust`` is not False),
left out of the search's fits and of the criterion, and from the criterion's truncation.  The
final parts are refitted with ``robust`` (default ``"auto"``) and, with ``model="extended"``,
as extended superquadrics (the structure is found with plain parts, so the criterion compares
like with like and the search runs at the plain fit's speed).

Cost.  Measured on 20 PSB train models (``tests/bench/profile_decompose.py --n 20``) before
these rules, 47% of the CPU went to the candidate splits' part fits, 19% to the
reassignments' refits, 13% to the criterion, 10% to the final (orthogonal) refits.  So:

- the final reassignment's and the merges' refits start from the part's previous parameters
  (a warm start: one polish instead of the multistart search; measured 3-4x cheaper at the
  same EOF); the reassignment between a split's halves refits afresh (warm starts there
  flipped a near-tied "keep the reassignment" decision with the point order);
- with several candidates, each is first fitted with the first moment start alone and the
  candidates are then fully fitted in the order of that cheap criterion, up to the first
  whose full fit lowers it.  (Taking the cheap winner alone, fully fitted, halved the CPU
  but missed splits on real scans: a cheap fit's criterion and the full search's differ in
  both directions);
- fits are cached by point set and options, so a set is never fitted twice.

The search's fits may thus be warm-started ones, whose ``config`` would not replay them;
every final part is therefore fitted afresh from its points (with the final options), and
the decomposition replays from ``res.config`` because every step is deterministic.

Criterion (a Bayesian information criterion on noise-scaled, two-sided residuals): over the
``N`` points not flagged as strays, with ``r_i`` the radial distance of point ``i`` to its
own part's surface, ``s_j`` the distance from surface sample ``j`` of the union's boundary
(``DEC.surface_samples`` per part, those inside another part left out) to the nearest point,
averaged per part and weighted by the part's point count, ``k`` the total number of model
parameters, ``R`` the cloud's RMS radius and ``DEC.noise_floor``, ``penalty`` from
:data:`shapelib.defaults.DEC`,

    s2  = 0.5 * (mean_i min(r_i^2, tau^2) + mean_j min(s_j^2, tau^2))
    BIC = N log(max(s2, (noise_floor * R)^2)) + penalty * k log N

Under Gaussian residuals this is the BIC of the parts model with the noise level estimated
from the data: a split is kept when it explains the points (and leaves less model surface
away from them) better than ``k log N`` allows.  ``tau`` is ``DEC.stray_sigmas`` robust
standard deviations (1.4826 times the median ``|r_i|``) of the state before the decision, the
same for both states compared: a stray farther than it costs the same wherever it lies, so
outliers neither pay for splits nor make parts of their own.  The floor keeps noise-free data
from splitting exact parts on rounding.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ._threads import single_threaded_blas
from .defaults import DEC, TOL
from .errors import InvalidParameterError, InvalidPointsError
from .fit_noise import sparse_points
from .parts import Part, PartsResult
from .result import FitResult

#: Options of :func:`shapelib.fit` that apply to the plain parts of the structure search; other
#: options go to the extended refit only (``model="extended"``).
_PLAIN_OPTIONS = frozenset({"eof", "optimizer", "robust", "multistart", "max_nfev",
                            "population", "generations", "crossover", "mutation_rate", "bits"})


def _check_int(name: str, v: Any, lo: int, hi: int | None = None) -> int:
    if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < lo or \
            (hi is not None and v > hi):
        rng = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
        raise InvalidParameterError(f"{name} must be an integer {rng}, got {v!r}")
    return int(v)


def _part_model(model: Any) -> str:
    m = str(model).lower()
    if m in ("superquadric", "superellipsoid", "superellipse"):
        return "superquadric"
    if m == "extended":
        return "extended"
    raise InvalidParameterError(f"model must be 'superquadric' or 'extended', got {model!r}")


def whole_frame(x: np.ndarray) -> dict[str, Any]:
    """The whole cloud's canonical frame: centroid (d,) and proper rotation (d, d) whose
    columns are the principal axes, largest variance first, signed by the third moment."""
    from .moments import canonical_axes

    c = x.mean(axis=0)
    rot = canonical_axes(x - c)
    if np.linalg.det(rot) < 0:
        rot[:, -1] *= -1.0
    return {"centre": c.tolist(), "rotation": rot.tolist()}


class _State:
    """Parts of the current decomposition: ``labels`` (N,) and one fit per part."""

    def __init__(self, labels: np.ndarray, fits: list[FitResult]) -> None:
        self.labels = labels
        self.fits = fits

    def indices(self, k: int) -> np.ndarray:
        return np.flatnonzero(self.labels == k)


class _Decomposer:
    def __init__(self, x: np.ndarray, *, seed: int, min_points: int, penalty: float,
                 reassign_rounds: int, robust: Any, fit_options: dict[str, Any]) -> None:
        self.x = x
        self.n, self.dim = x.shape
        self.seed = seed
        self.min_points = min_points
        self.penalty = penalty
        self.rounds = reassign_rounds
        self.opts = fit_options
        rms = float(np.sqrt(np.mean(np.sum((x - x.mean(0)) ** 2, axis=1))))
        self.floor2 = (DEC.noise_floor * rms) ** 2
        self.nfev = 0
        self.n_fits = 0
        from scipy.spatial import cKDTree

        dd, _ = cKDTree(x).query(x, k=max(DEC.spacing_neighbours, DEC.stray_neighbours) + 1)
        self.link = DEC.link_spacings * float(np.median(dd[:, DEC.spacing_neighbours]))
        strays = sparse_points(x, dk=dd[:, DEC.stray_neighbours])
        use_all = robust is False or float(np.mean(strays)) <= TOL.sparse_fraction
        self.keep = np.ones(self.n, bool) if use_all else ~strays
        self.tree = cKDTree(x[self.keep])
        self._samples: dict[int, tuple[FitResult, np.ndarray, np.ndarray]] = {}
        self._outside: dict[tuple[int, int], tuple[FitResult, np.ndarray]] = {}
        self._fits: dict[tuple[Any, ...], tuple[np.ndarray, FitResult]] = {}
        self.n_cached = 0

    # ---------------------------------------------------------------- fits
    def fit(self, idx: np.ndarray, model: str = "superquadric",
            extra: dict[str, Any] | None = None, final: bool = False,
            start: FitResult | None = None) -> FitResult | None:
        """The part fit of ``x[idx]`` (in the search: of its points not flagged as strays),
        or None when those points cannot be fitted (too few, coplanar or collinear).

        ``start`` (search fits only): a warm start, polished from that part's parameters
        alone instead of the fit's multistart search (module docstring, "Cost").  Fits are
        cached by point set (and options): a set fitted once is not fitted again.
        """
        from .fit import _fit, fit

        opts = {**self.opts, **(extra or {})}
        if model != "extended":
            # the search's parts end in their EOF's optimum; the final 3D parts in the
            # orthogonal distance with the rim prior (module docstring)
            opts.setdefault("finish", "orthogonal" if final and self.dim == 3 else "eof")
        if not final:
            idx = idx[self.keep[idx]]
        warm = start is not None and not final and model != "extended" and \
            opts.get("optimizer", "lm") == "lm"
        key = (idx.tobytes(), model, final, repr(sorted(extra.items())) if extra else "")
        # a set's fresh (searched) fit is reused for a warm refit of it too
        hit = self._fits.get((*key, False)) or (self._fits.get((*key, True)) if warm else None)
        if hit is not None:
            self.n_cached += 1
            return hit[1]
        try:
            if warm:
                assert start is not None
                res = _fit(self.x[idx], model=model, seed=self.seed, start=start.params,
                           **opts)
            else:
                res = fit(self.x[idx], model=model, seed=self.seed, **opts)
        except InvalidPointsError:
            return None
        self._fits[(*key, warm)] = (idx, res)
        self.nfev += int(res.nfev)
        self.n_fits += 1
        return res

    # ---------------------------------------------------------------- criterion
    def residuals(self, st: _State) -> np.ndarray:
        """Radial distance (N,) of each point to its own part."""
        r = np.empty(self.n)
        for k, f in enumerate(st.fits):
            idx = st.indices(k)
            r[idx] = f.radial_distance(self.x[idx])
        return r

    def stray2(self, st: _State) -> float:
        """Squared truncation distance of the criterion, from ``st``'s residuals."""
        r = self.residuals(st)[self.keep]
        tau = DEC.stray_sigmas * 1.4826 * float(np.median(np.abs(r)))
        return max(tau * tau, self.floor2)

    def bic(self, st: _State, tau2: float) -> float:
        counts = [int(np.count_nonzero(self.keep & (st.labels == k)))
                  for k in range(len(st.fits))]
        return self.score(self.residuals(st)[self.keep], st.fits, counts, tau2)

    def score(self, r: np.ndarray, fits: list[FitResult], counts: list[int],
              tau2: float) -> float:
        """The criterion from the points' residuals ``r`` (kept points), the parts and their
        kept point counts (see the module docstring)."""
        n = len(r)
        s2 = 0.5 * (float(np.mean(np.minimum(r * r, tau2)))
                    + self.surface_cost(fits, counts, tau2))
        k = sum(_n_params(f) for f in fits)
        return float(n * np.log(max(s2, self.floor2)) + self.penalty * k * np.log(n))

    def surface_cost(self, fits: list[FitResult], counts: list[int], tau2: float) -> float:
        """Mean truncated squared distance from the union's boundary to the cloud: each
        part's surface samples outside every other part, to the nearest kept point, the parts
        weighted by their point counts."""
        tot = 0.0
        for f, c in zip(fits, counts, strict=True):
            d2 = self.samples(f)
            mask = np.ones(len(d2), bool)
            for g in fits:
                if g is not f:
                    mask &= self.outside(f, g)
            if mask.any():
                tot += c * float(np.mean(np.minimum(d2[mask], tau2)))
        return tot / max(sum(counts), 1)

    def samples(self, f: FitResult) -> np.ndarray:
        """Squared distances (m,) from ``f``'s surface samples to the nearest kept point."""
        hit = self._samples.get(id(f))
        if hit is None:
            from .superquadric import sample_surface

            pts = sample_surface(f.params, DEC.surface_samples, seed=self.seed,
                                 resolution=DEC.surface_resolution)
            d, _ = self.tree.query(pts)
            hit = (f, pts, d * d)  # f kept alive so its id is not reused
            self._samples[id(f)] = hit
        return hit[2]

    def outside(self, f: FitResult, g: FitResult) -> np.ndarray:
        """(m,) bool: which of ``f``'s surface samples lie outside part ``g``."""
        key = (id(f), id(g))
        hit = self._outside.get(key)
        if hit is None:
            self.samples(f)
            hit = (g, g.inside_outside(self._samples[id(f)][1]) >= 1.0)
            self._outside[key] = hit
        return hit[1]

    # ---------------------------------------------------------------- splitting
    def splits(self, idx: np.ndarray, f: FitResult, tau2: float
               ) -> list[tuple[np.ndarray, np.ndarray, str]]:
        """Candidate halves of ``idx``: the concavity split, the strays' largest connected
        group, and 2-means (each when it leaves ``min_points`` on both sides)."""
        from .segment import find_split

        xs = self.x[idx]
        err = f.radial_distance(xs)
        sides = []
        plane = find_split(xs, err, min_points=self.min_points)
        if plane is not None:
            sides.append(((xs - plane.point) @ plane.normal > 0, "concavity"))
        group = self.stray_group(xs, err, tau2)
        if group is not None:
            sides.append((group, "strays"))
        sides.append((_two_means(xs, 0), "2-means"))
        return [(idx[s], idx[~s], how) for s, how in sides
                if min(s.sum(), (~s).sum()) >= self.min_points]

    def stray_group(self, xs: np.ndarray, err: np.ndarray, tau2: float) -> np.ndarray | None:
        """Mask (k,) of the largest connected group of points farther than ``tau`` from the
        part (linked within ``DEC.link_spacings`` times the cloud's point spacing), or None."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components
        from scipy.spatial import cKDTree

        bad = np.flatnonzero(err * err > tau2)
        if bad.size < self.min_points:
            return None
        pairs = cKDTree(xs[bad]).query_pairs(self.link, output_type="ndarray")
        m = bad.size
        graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(m, m))
        _, comp = connected_components(graph, directed=False)
        counts = np.bincount(comp)
        best = int(np.argmax(counts))
        if counts[best] < self.min_points:
            return None
        mask = np.zeros(len(xs), bool)
        mask[bad[comp == best]] = True
        return mask

    # ---------------------------------------------------------------- reassignment
    def reassign(self, st: _State, rounds: int, among: tuple[int, ...] | None = None
                 ) -> _State:
        """Rounds of nearest-surface reassignment and refits (see module docstring, step 4);
        ``among``: only points of these parts move, and only between them."""
        labels, fits = st.labels, list(st.fits)
        for _ in range(rounds):
            dist = np.stack([np.abs(f.radial_distance(self.x)) for f in fits])
            if among is not None:  # points of other parts stay; movers go to `among` only
                mov = np.isin(labels, among)
                others = np.setdiff1d(np.arange(len(fits)), among)
                dist[np.ix_(others, np.flatnonzero(mov))] = np.inf
                fixed = np.flatnonzero(~mov)
                dist[:, fixed] = np.inf
                dist[labels[fixed], fixed] = 0.0
            alive = np.ones(len(fits), bool)
            while True:
                d = np.where(alive[:, None], dist, np.inf)
                new = np.argmin(d, axis=0)
                counts = np.bincount(new, minlength=len(fits))
                small = np.flatnonzero(alive & (counts < self.min_points))
                if small.size == 0:
                    break
                alive[small[np.argmin(counts[small])]] = False
            if alive.sum() < 1:  # pragma: no cover - every part below min_points
                break
            keep = np.flatnonzero(alive)
            remap = -np.ones(len(fits), int)
            remap[keep] = np.arange(keep.size)
            new = remap[new]
            old = remap[labels]
            changed = [k for k in range(keep.size)
                       if not np.array_equal(new == k, old == k)]
            if not changed and keep.size == len(fits):
                break
            fits = [fits[k] for k in keep]
            failed = False
            for k in changed:
                g = self.fit(np.flatnonzero(new == k), start=fits[k] if among is None else None)
                if g is None:
                    failed = True
                    break
                fits[k] = g
            if failed:  # a degenerate group: keep the state before this round
                break
            labels = new
        return _State(labels, fits)

    # ---------------------------------------------------------------- driver
    def run(self, max_parts: int) -> tuple[_State, list[dict[str, Any]], str, float, float]:
        root = self.fit(np.arange(self.n))
        if root is None:  # pragma: no cover - check_points rejects what fit rejects
            raise InvalidPointsError("points cannot be fitted by a single part")
        st = _State(np.zeros(self.n, int), [root])
        single_rms = float(np.sqrt(np.mean(self.residuals(st) ** 2)))
        final: set[bytes] = set()  # index sets known not to split
        history: list[dict[str, Any]] = []
        reason = f"max_parts={max_parts} reached"
        while len(st.fits) < max_parts:
            r = self.residuals(st)
            cand = []
            for k in range(len(st.fits)):
                idx = st.indices(k)
                if len(idx) >= 2 * self.min_points and idx.tobytes() not in final:
                    cand.append((-float(r[idx] @ r[idx]), k))
            if not cand:
                reason = "no part's split lowers the criterion"
                break
            k = min(cand)[1]
            idx = st.indices(k)
            tau2 = self.stray2(st)
            cur = self.bic(st, tau2)
            nxt = self.try_split(st, k, tau2, cur, history)
            if nxt is not None:
                nxt = self.merge(nxt, tau2, history)
            if nxt is None or len(nxt.fits) <= len(st.fits):
                final.add(idx.tobytes())  # no split, or one merged straight back
            if nxt is not None:
                st = nxt
        if len(st.fits) > 1 and self.rounds > 0:
            moved = self.reassign(st, self.rounds)
            tau2 = self.stray2(st)
            if self.bic(moved, tau2) <= self.bic(st, tau2):
                st = moved
            st = self.merge(st, tau2, history)
        return st, history, reason, self.bic(st, self.stray2(st)), single_rms

    def merge(self, st: _State, tau2: float, history: list[dict[str, Any]]) -> _State:
        """Merge parts while it lowers the criterion: part ``j``'s points given to part ``i``
        as it stands (no refit to judge; ``i`` is refitted on the union once merged).  Removes
        duplicates (the two halves of one superquadric each fitting the whole of it)."""
        while len(st.fits) > 1:
            cur = self.bic(st, tau2)
            dist = np.stack([f.radial_distance(self.x) for f in st.fits])
            own = dist[st.labels, np.arange(self.n)]
            counts = [int(np.count_nonzero(self.keep & (st.labels == k)))
                      for k in range(len(st.fits))]
            best: tuple[float, int, int] | None = None
            for j in range(len(st.fits)):
                mj = st.labels == j
                rest = [f for m, f in enumerate(st.fits) if m != j]
                for i in range(len(st.fits)):
                    if i == j:
                        continue
                    r = np.where(mj, dist[i], own)[self.keep]
                    c = [counts[m] + (counts[j] if m == i else 0)
                         for m in range(len(st.fits)) if m != j]
                    b = self.score(r, rest, c, tau2)
                    if best is None or b < best[0]:
                        best = (b, i, j)
            if best is None or best[0] >= cur:
                break
            _, i, j = best
            labels = st.labels.copy()
            labels[labels == j] = i
            g = self.fit(np.flatnonzero(labels == i), start=st.fits[i])
            if g is None:  # pragma: no cover - a union of two fittable parts is fittable
                break
            fits = list(st.fits)
            fits[i] = g
            del fits[j]
            labels[labels > j] -= 1
            merged = _State(labels, fits)
            bm = self.bic(merged, tau2)
            if bm >= cur:  # the refitted union scores worse than the estimate: keep both
                break
            history.append({"part": j, "n_parts": len(st.fits), "bic": bm, "accepted": True,
                            "how": f"merged into {i}"})
            st = merged
        return st

    def split_state(self, st: _State, k: int, a: np.ndarray, b: np.ndarray,
                    extra: dict[str, Any] | None) -> _State | None:
        """``st`` with part ``k``'s points ``a`` kept as part ``k`` and ``b`` made a new last
        part, both fitted (with fit options ``extra``), or None if one cannot be."""
        fa, fb = self.fit(a, extra=extra), self.fit(b, extra=extra)
        if fa is None or fb is None:
            return None
        labels = st.labels.copy()
        labels[b] = len(st.fits)
        return _State(labels, [*st.fits[:k], fa, *st.fits[k + 1:], fb])

    def try_split(self, st: _State, k: int, tau2: float, cur: float,
                  history: list[dict[str, Any]]) -> _State | None:
        """The state with part ``k`` split (its candidates fully fitted in the order of their
        cheap criterion, the first that lowers it taken, then reassigned between the
        halves), or None."""
        n_old = len(st.fits)
        cands = self.splits(st.indices(k), st.fits[k], tau2)
        if len(cands) > 1:
            # ranked on cheap fits (the first moment start alone; module docstring, "Cost")
            cheap = [(self.split_state(st, k, a, b, {"multistart": False}), i)
                     for i, (a, b, _) in enumerate(cands)]
            ranked = sorted((self.bic(t, tau2), i) for t, i in cheap if t is not None)
            cands = [cands[i] for _, i in ranked]
        best: tuple[float, _State, str] | None = None
        for a, b, how in cands:  # fully fitted in that order, up to the first that lowers it
            trial = self.split_state(st, k, a, b, None)
            if trial is None:
                continue
            bt = self.bic(trial, tau2)
            if best is None or bt < best[0]:
                best = (bt, trial, how)
            if bt < cur:
                break
        if best is None or best[0] >= cur:
            history.append({"part": k, "n_parts": n_old, "bic": cur, "accepted": False,
                            "how": "none" if best is None else best[2]})
            return None
        bt, trial, how = best
        history.append({"part": k, "n_parts": n_old, "bic": bt, "accepted": True, "how": how})
        moved = self.reassign(trial, 1, among=(k, n_old))
        return moved if self.bic(moved, tau2) <= bt else trial


def _n_params(f: FitResult) -> int:
    n = getattr(f.params, "n_params", None)
    if n is not None:
        return int(n)
    return 11 if f.params.dim == 3 else 6


def _two_means(x: np.ndarray, axis: int) -> np.ndarray:
    """Boolean side (N,) of a 2-means clustering started by the sign along principal axis
    ``axis`` (0: largest variance; deterministic)."""
    from .moments import canonical_axes

    c = x.mean(axis=0)
    side = (x - c) @ canonical_axes(x - c)[:, axis] > 0
    for _ in range(DEC.split_fallback_iters):
        if side.all() or not side.any():
            break
        ca, cb = x[side].mean(axis=0), x[~side].mean(axis=0)
        new = np.sum((x - ca) ** 2, axis=1) < np.sum((x - cb) ** 2, axis=1)
        if np.array_equal(new, side):
            break
        side = new
    return side


def decompose(points: Any, max_parts: int = 8, seed: int = 0, model: str = "superquadric", *,
              min_points: int | None = None, penalty: float = DEC.penalty,
              reassign_rounds: int = DEC.reassign_rounds, **fit_options: Any) -> PartsResult:
    """Decompose a cloud into superquadric parts, the number of parts chosen by the data.

    See the module docstring for the algorithm and the criterion.

    Parameters
    ----------
    points : (N, 3) or (N, 2) array_like
        Surface samples, any units and pose.
    max_parts : int in [1, DEC.max_parts_limit]
        Most parts.
    seed : int
        Seed of every fit (stored in ``config``).
    model : {"superquadric", "extended"}
        Model of every part (``"superquadric"`` gives superellipses in 2D).
    min_points : int, optional
        Fewest points of a part (default ``max(DEC.min_points_floor, DEC.min_share * N)``).
    penalty : float > 0
        Factor on the criterion's ``k log N`` term (1: the plain BIC).
    reassign_rounds : int >= 0
        Rounds of the final reassignment over every part (step 5).
    robust : {"auto", True, False}, optional keyword
        The robust stage of the final part fits; the search runs without it (module docstring).
    **fit_options
        Passed to every part's :func:`shapelib.fit` (``eof``, ``multistart``,
        ``max_nfev``...; extended options such as ``control_points`` go to the extended refit).

    Returns
    -------
    PartsResult
    """
    from .fit import versions
    from .validate import check_points

    t0 = time.perf_counter()
    x = check_points(points)
    n, dim = x.shape
    max_parts = _check_int("max_parts", max_parts, 1, DEC.max_parts_limit)
    seed = _check_int("seed", seed, 0)
    part_model = _part_model(model)
    n_par = 11 if dim == 3 else 6
    if min_points is None:
        min_points = max(DEC.min_points_floor, int(np.ceil(DEC.min_share * n)))
    min_points = _check_int("min_points", min_points, TOL.min_points_factor * n_par)
    if isinstance(penalty, bool) or not isinstance(penalty, int | float) or \
            not np.isfinite(penalty) or penalty <= 0:
        raise InvalidParameterError(f"penalty must be a finite number > 0, got {penalty!r}")
    reassign_rounds = _check_int("reassign_rounds", reassign_rounds, 0)
    if "control_points" in fit_options and part_model != "extended":
        raise InvalidParameterError("control_points needs model='extended'")
    robust = fit_options.pop("robust", "auto")
    if robust not in ("auto", True, False):
        raise InvalidParameterError(f"robust must be 'auto', True or False; got {robust!r}")
    plain = {k: v for k, v in fit_options.items() if k in _PLAIN_OPTIONS}
    ext_only = {k: v for k, v in fit_options.items() if k not in _PLAIN_OPTIONS}
    if ext_only and part_model != "extended":
        raise InvalidParameterError(
            f"unknown option(s) {', '.join(sorted(ext_only))} for model='superquadric'")
    with single_threaded_blas():
        dec = _Decomposer(x, seed=seed, min_points=min_points, penalty=float(penalty),
                          reassign_rounds=reassign_rounds, robust=robust,
                          fit_options={**plain, "robust": False})
        st, history, reason, bic, single_rms = dec.run(max_parts)
        r = dec.residuals(st)
        fits = list(st.fits)
        # every final part fitted afresh (the search's fits may be warm-started ones, which
        # their own config would not replay)
        for k in range(len(fits)):
            g = dec.fit(st.indices(k), model=part_model,
                        extra={**ext_only, "robust": robust}, final=True)
            if g is not None:
                fits[k] = g
    vols = np.array([max(float(f.volume), 0.0) for f in fits])
    vshare = vols / vols.sum() if vols.sum() > 0 else np.full(len(fits), 1.0 / len(fits))
    parts = tuple(
        Part(fit=f, indices=_ro_int(st.indices(k)), point_share=float(np.mean(st.labels == k)),
             volume_share=float(vshare[k]))
        for k, f in enumerate(fits))
    bad = [f"part {k}: {f.message}" for k, f in enumerate(fits) if not f.success]
    message = f"{len(parts)} part{'s' if len(parts) != 1 else ''}; stopped: {reason}"
    if bad:
        message += "; not converged: " + "; ".join(bad)
    config: dict[str, Any] = {"max_parts": max_parts, "seed": seed, "model": part_model,
                              "min_points": min_points, "penalty": float(penalty),
                              "reassign_rounds": reassign_rounds, "robust": robust,
                              **fit_options}
    metrics: dict[str, Any] = {
        "criterion": "bic", "bic": bic, "history": history,
        "rms_radial": float(np.sqrt(np.mean(r ** 2))), "single_rms_radial": single_rms,
        "frame": whole_frame(x), "n_fits": dec.n_fits,
        "n_cached_fits": dec.n_cached, "versions": versions(),
    }
    return PartsResult(parts=parts, eof=float(sum(f.eof for f in fits)),
                       eof_name=fits[0].eof_name, success=not bad, message=message,
                       nfev=dec.nfev, runtime_s=time.perf_counter() - t0, n_points=n,
                       config=config, metrics=metrics)


def _ro_int(a: np.ndarray) -> np.ndarray:
    out = np.array(a, dtype=int, copy=True)
    out.setflags(write=False)
    return out


__all__ = ["decompose", "whole_frame"]
