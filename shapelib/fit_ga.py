"""A vectorised, seeded genetic-algorithm minimiser with binary-encoded genes.

This is the global search used by the superquadric-recovery method: every parameter is a
``bits``-bit gene, the population is bred by roulette-wheel (fitness-proportionate) selection,
one-point / two-point / uniform crossover and single-point mutation, and the ``elite`` best
individuals survive unchanged.  All work inside a generation is done with numpy over the whole
population; the objective is called once per generation with every new candidate as one
``(m, n)`` array.

Encoding
--------
Each gene is a **reflected binary Gray code** of an integer ``k`` in ``0 .. 2**bits - 1``,
decoded linearly onto the closed interval ``[lower, upper]``::

    x = lower * (1 - k / K) + upper * (k / K),    K = 2**bits - 1

so ``k = 0`` gives exactly ``lower`` and ``k = K`` exactly ``upper``.  Gray code was chosen over
plain binary because neighbouring grid points then differ in a single bit: the single-point
mutation can always make the smallest step, and there are no "Hamming cliffs" (for example
``0111 -> 1000``) that trap plain-binary GAs next to an optimum.  The grid step of parameter
``j`` is ``(upper[j] - lower[j]) / K``; the GA cannot resolve anything finer.

Reproducibility
---------------
All randomness comes from one ``np.random.default_rng(seed)``; every generation draws the same
amount of random numbers whatever the outcome, so the same seed (and a deterministic objective)
gives a bit-identical :class:`GAResult`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import InvalidParameterError

__all__ = ["CROSSOVER_KINDS", "GAResult", "ga_minimize"]

#: Names accepted by ``ga_minimize(crossover=...)``.
CROSSOVER_KINDS: tuple[str, ...] = ("one-point", "two-point", "uniform")

# Roulette fitness of the worst *finite* cost, relative to 1.0 for the best.  Small enough to
# give strong selection pressure (best : worst = 101 : 1), non-zero so that the worst feasible
# individual can still be chosen and an all-but-one-equal population keeps some diversity.
_FITNESS_FLOOR = 0.01

# Stop reasons (``GAResult.status``).
STATUS_MAX_GENERATIONS = 0
STATUS_STALLED = 1
STATUS_TARGET = 2
STATUS_CALLBACK = 3

Objective = Callable[[np.ndarray], Any]
Callback = Callable[[int, np.ndarray, float], Any]


@dataclass(frozen=True)
class GAResult:
    """Outcome of :func:`ga_minimize`, in the manner of :class:`scipy.optimize.OptimizeResult`.

    Attributes
    ----------
    x : (n,) float, read-only
        Best parameter vector found (a grid point of the encoding, within ``[lower, upper]``).
    fun : float
        Its cost, ``objective(x[None])[0]``; ``inf`` if no candidate ever had a finite cost.
    nfev : int
        Number of candidate rows passed to the objective (elites are not re-evaluated).
    nit : int
        Number of generations run (the initial population is generation 0, so ``nit >= 1``).
    success : bool
        True when the run stopped because the best cost reached ``target`` or stopped
        improving for ``stall_generations``, and the best cost is finite.  Running out of
        ``generations`` or being stopped by the callback is reported, not raised, as
        ``success=False`` (as :func:`scipy.optimize.differential_evolution` does).
    status : int
        Why it stopped: 0 generations exhausted, 1 stalled, 2 target reached, 3 callback.
    message : str
        Human-readable reason for stopping.
    history : (nit,) float, read-only
        Best cost found so far after each generation (non-increasing).
    population_size : int
        Individuals per generation.
    """

    x: np.ndarray
    fun: float
    nfev: int
    nit: int
    success: bool
    status: int
    message: str
    history: np.ndarray
    population_size: int


# --------------------------------------------------------------------------------------------
# argument checks


def _check_int(name: str, value: Any, lo: int, hi: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise InvalidParameterError(f"{name} must be an integer, got {value!r}")
    v = int(value)
    if v < lo or (hi is not None and v > hi):
        rng = f">= {lo}" if hi is None else f"in {lo}..{hi}"
        raise InvalidParameterError(f"{name} must be {rng}, got {v}")
    return v


def _check_rate(name: str, value: Any) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"{name} must be a number in [0, 1], got {value!r}") from None
    if not 0.0 <= v <= 1.0:  # also rejects nan
        raise InvalidParameterError(f"{name} must be in [0, 1], got {value!r}")
    return v


def _as_bounds(name: str, value: Any) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"{name} must be a 1-D array of floats") from None
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1 or arr.size == 0:
        raise InvalidParameterError(f"{name} must be a non-empty 1-D array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidParameterError(f"{name} must be finite")
    return arr


def _as_x0(x0: Any, n: int, population: int) -> np.ndarray:
    try:
        arr = np.array(x0, dtype=float)
    except (TypeError, ValueError):
        raise InvalidParameterError("x0 must be an (n,) or (k, n) array of floats") from None
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != n:
        raise InvalidParameterError(
            f"x0 must have shape ({n},) or (k, {n}) to match lower/upper, got {np.shape(x0)}"
        )
    if arr.shape[0] > population:
        raise InvalidParameterError(
            f"x0 has {arr.shape[0]} rows but population is only {population}"
        )
    if not np.all(np.isfinite(arr)):
        raise InvalidParameterError("x0 must be finite")
    return arr


# --------------------------------------------------------------------------------------------
# encoding


class _Codec:
    """Gray-code chromosome <-> parameter vector, for ``n`` genes of ``bits`` bits each.

    A chromosome is a ``(n * bits,)`` bool row, gene ``j`` in columns ``j*bits .. (j+1)*bits``,
    most significant bit first.
    """

    def __init__(self, lower: np.ndarray, upper: np.ndarray, bits: int) -> None:
        self.lower = lower
        self.upper = upper
        self.n = lower.size
        self.bits = bits
        self.length = self.n * bits
        self.kmax = float(2**bits - 1)
        # Integers up to 2**52 - 1 and sums of distinct powers of two below 2**53 are exact in
        # float64, so a float matmul packs the bits into integers exactly.
        self._weights = 2.0 ** np.arange(bits - 1, -1, -1, dtype=float)
        self._shifts = np.arange(bits - 1, -1, -1, dtype=np.uint64)
        self._xor_shifts = [np.uint64(1 << i) for i in range(6) if (1 << i) < bits]

    def decode(self, chrom: np.ndarray) -> np.ndarray:
        """(m, n*bits) bool -> (m, n) float within [lower, upper]."""
        g = chrom.reshape(chrom.shape[0], self.n, self.bits).view(np.uint8)
        k = (g @ self._weights).astype(np.uint64)  # (m, n) Gray-coded integers
        # Gray -> binary is a prefix XOR over the bits, done in <= 6 shift steps; measured
        # ~25 us/generation cheaper than np.bitwise_xor.accumulate at P=64, n=11, bits=16.
        for s in self._xor_shifts:
            k ^= k >> s
        t = k.astype(float) / self.kmax  # (m, n) in [0, 1]
        x = self.lower * (1.0 - t) + self.upper * t
        return np.clip(x, self.lower, self.upper)  # guard against 1-ulp rounding

    def encode(self, x: np.ndarray) -> np.ndarray:
        """(k, n) float -> (k, n*bits) bool, nearest grid point after clipping to bounds."""
        t = (np.clip(x, self.lower, self.upper) - self.lower) / (self.upper - self.lower)
        k = np.clip(np.rint(t * self.kmax), 0.0, self.kmax).astype(np.uint64)
        gray = k ^ (k >> np.uint64(1))
        bits = (gray[..., None] >> self._shifts) & np.uint64(1)
        return bits.astype(bool).reshape(x.shape[0], self.length)


# --------------------------------------------------------------------------------------------
# operators


def _roulette_probabilities(costs: np.ndarray) -> np.ndarray:
    """Selection probabilities (P,) from costs (P,) (non-finite = infeasible).

    Fitness is window scaling on the finite costs: ``f = (c_max - c) / (c_max - c_min) + floor``
    with ``floor = _FITNESS_FLOOR``, so the best finite individual has ``1 + floor`` and the worst
    finite one ``floor``.  Infeasible individuals get zero fitness.  If all finite costs are
    equal every finite individual gets the same fitness; if none is finite, selection is uniform.
    """
    finite = np.isfinite(costs)
    if not finite.any():
        return np.full(costs.size, 1.0 / costs.size)
    cf = costs[finite]
    c_min, c_max = cf.min(), cf.max()
    spread = c_max - c_min
    fit = np.zeros(costs.size)
    if spread > 0 and np.isfinite(spread):
        fit[finite] = (c_max - cf) / spread + _FITNESS_FLOOR
    else:  # all equal, or the spread overflows float64: rank nothing, keep the feasible ones
        fit[finite] = 1.0
    return fit / fit.sum()


def _roulette(prob: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """Draw ``count`` indices with probabilities ``prob`` (one spin of the wheel each)."""
    cum = np.cumsum(prob)
    idx = np.searchsorted(cum, rng.random(count) * cum[-1], side="right")
    return np.minimum(idx, prob.size - 1)


def _crossover_masks(
    kind: str, pairs: int, length: int, rate: float, rng: np.random.Generator
) -> np.ndarray:
    """(pairs, length) bool: True where child 1 takes parent A's bit (child 2 takes B's)."""
    cols = np.arange(length)
    if kind == "one-point":
        cut = rng.integers(1, length, size=pairs)  # cut between bits cut-1 and cut
        mask = cols < cut[:, None]
    elif kind == "two-point":
        # Two distinct cut points in 1..length-1; the segment between them is exchanged.  With
        # a 2-bit chromosome only one cut exists and this degenerates to one-point crossover.
        a = rng.integers(1, length, size=pairs)
        b = rng.integers(1, max(length - 1, 2), size=pairs)
        if length >= 3:
            b = b + (b >= a)
        else:
            b = np.full(pairs, length)
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        mask = (cols < lo[:, None]) | (cols >= hi[:, None])
    else:  # uniform
        mask = rng.random((pairs, length)) < 0.5
    keep = rng.random(pairs) >= rate  # pairs that are copied without crossover
    mask[keep] = True
    return mask


# --------------------------------------------------------------------------------------------
# driver


def _evaluate(objective: Objective, x: np.ndarray) -> np.ndarray:
    out = np.asarray(objective(x), dtype=float)
    if out.shape != (x.shape[0],):
        raise InvalidParameterError(
            f"objective must return an array of shape ({x.shape[0]},) for an input of shape "
            f"{x.shape}, got shape {out.shape}"
        )
    # nan, +inf and -inf all mean "infeasible": treated as the worst possible cost.
    return np.where(np.isfinite(out), out, np.inf)


def ga_minimize(
    objective: Objective,
    lower: Any,
    upper: Any,
    *,
    bits: int = 16,
    population: int = 64,
    generations: int = 150,
    crossover: str = "two-point",
    crossover_rate: float = 0.9,
    mutation_rate: float = 0.1,
    elite: int = 2,
    seed: Any = 0,
    x0: Any = None,
    stall_generations: int | None = 40,
    target: float | None = None,
    callback: Callback | None = None,
) -> GAResult:
    """Minimise ``objective`` over the box ``[lower, upper]`` with a binary genetic algorithm.

    Parameters
    ----------
    objective : callable ``(m, n) float -> (m,) float``
        Vectorised cost to minimise: row ``i`` of the input is one candidate.  It may return
        ``nan`` or ``+-inf`` for infeasible candidates; those rank as the worst.  It must be
        deterministic: elite individuals are carried over with their previous cost, not
        re-evaluated.
    lower, upper : (n,) float
        Finite bounds with ``lower < upper`` elementwise and ``upper - lower`` finite.
    bits : int, 2..52
        Bits per gene; the grid has ``2**bits`` points per parameter (see module docstring).
    population : int, >= 2
        Individuals per generation.
    generations : int, >= 1
        Maximum number of generations, counting the initial population as generation 0.
    crossover : {"one-point", "two-point", "uniform"}
        Crossover operator, applied to the whole ``n * bits`` chromosome (cuts may fall inside
        a gene).
    crossover_rate : float in [0, 1]
        Probability that a selected pair is crossed over (otherwise both are copied).
    mutation_rate : float in [0, 1]
        Probability that a child has exactly one uniformly chosen bit flipped.
    elite : int, 0 <= elite < population
        Number of best individuals copied unchanged into the next generation.
    seed : int, numpy SeedSequence / Generator, or None
        Passed to :func:`numpy.random.default_rng`.  ``None`` draws fresh OS entropy.
    x0 : (n,) or (k, n) float, optional
        Individuals placed in the initial population (``k <= population``), clipped to the
        bounds and rounded to the nearest grid point; the other rows are uniform random bits.
    stall_generations : int >= 1, or None
        Stop when the best cost has not strictly decreased for this many generations.
        ``None`` disables the test.
    target : float, optional
        Stop as soon as the best cost is ``<= target``.
    callback : callable ``(generation: int, best_x: (n,) float, best_cost: float)``, optional
        Called after every generation (including generation 0) with the best so far; if it
        returns ``True`` the run stops.

    Returns
    -------
    GAResult
        ``x``, ``fun``, ``nfev``, ``nit``, ``success``, ``status``, ``message``, ``history``
        and ``population_size``.  Not converging is reported in ``success`` / ``message``, not
        raised.

    Raises
    ------
    InvalidParameterError
        If an argument is out of range or of the wrong shape (the message names it), or if
        ``objective`` returns an array of the wrong shape.

    Notes
    -----
    One generation, for ``P = population`` and ``E = elite``: the ``E`` best individuals are
    copied; ``P - E`` children are bred from parent pairs drawn by roulette wheel (see
    ``_roulette_probabilities`` for the cost -> fitness transform), crossed over with
    probability ``crossover_rate`` and mutated; only the children are evaluated, so
    ``nfev = P + (nit - 1) * (P - E)``.
    """
    # ---- argument checks, all before any work
    if not callable(objective):
        raise InvalidParameterError("objective must be callable")
    lo = _as_bounds("lower", lower)
    hi = _as_bounds("upper", upper)
    if lo.shape != hi.shape:
        raise InvalidParameterError(
            f"lower and upper must have the same shape, got {lo.shape} and {hi.shape}"
        )
    bad = np.flatnonzero(~(lo < hi))
    if bad.size:
        i = int(bad[0])
        raise InvalidParameterError(
            f"lower must be < upper elementwise; lower[{i}]={lo[i]!r} >= upper[{i}]={hi[i]!r}"
        )
    with np.errstate(over="ignore"):
        if not np.all(np.isfinite(hi - lo)):
            raise InvalidParameterError("upper - lower must be finite (bounds too far apart)")
    bits = _check_int("bits", bits, 2, 52)
    population = _check_int("population", population, 2)
    generations = _check_int("generations", generations, 1)
    if crossover not in CROSSOVER_KINDS:
        raise InvalidParameterError(
            f"crossover must be one of {', '.join(CROSSOVER_KINDS)}; got {crossover!r}"
        )
    crossover_rate = _check_rate("crossover_rate", crossover_rate)
    mutation_rate = _check_rate("mutation_rate", mutation_rate)
    elite = _check_int("elite", elite, 0)
    if elite >= population:
        raise InvalidParameterError(f"elite must be < population ({population}), got {elite}")
    if stall_generations is not None:
        stall_generations = _check_int("stall_generations", stall_generations, 1)
    if target is not None:
        try:
            target = float(target)
        except (TypeError, ValueError):
            raise InvalidParameterError(f"target must be a number, got {target!r}") from None
        if math.isnan(target):
            raise InvalidParameterError("target must not be nan")
    if callback is not None and not callable(callback):
        raise InvalidParameterError("callback must be callable or None")
    seeds = None if x0 is None else _as_x0(x0, lo.size, population)
    try:
        rng = np.random.default_rng(seed)
    except (TypeError, ValueError) as exc:
        msg = f"seed is not accepted by numpy.random.default_rng: {exc}"
        raise InvalidParameterError(msg) from None

    codec = _Codec(lo, hi, bits)
    length = codec.length
    n_children = population - elite
    n_pairs = (n_children + 1) // 2
    child_rows = np.arange(n_children)

    # ---- generation 0
    pop = rng.random((population, length)) < 0.5
    if seeds is not None:
        pop[: seeds.shape[0]] = codec.encode(seeds)
    xs = codec.decode(pop)
    costs = _evaluate(objective, xs)
    nfev = population

    history = np.empty(generations)
    best_i = int(np.argmin(costs))
    best_x, best_cost = xs[best_i].copy(), float(costs[best_i])
    last_improved = 0

    generation = 0
    while True:
        history[generation] = best_cost
        stop_cb = bool(callback(generation, best_x.copy(), best_cost)) if callback else False
        if target is not None and best_cost <= target:
            status = STATUS_TARGET
            message = f"Best cost {best_cost:.6g} reached target {target:.6g}."
            break
        if stop_cb:
            status, message = STATUS_CALLBACK, "Callback requested stop."
            break
        if stall_generations is not None and generation - last_improved >= stall_generations:
            status = STATUS_STALLED
            message = f"Best cost did not improve for {stall_generations} generations."
            break
        if generation + 1 >= generations:
            status = STATUS_MAX_GENERATIONS
            message = f"Maximum number of generations ({generations}) reached."
            break
        generation += 1

        # ---- breed: elites, roulette selection, crossover, single-point mutation
        order = np.argsort(costs, kind="stable")
        elite_idx = order[:elite]
        parents = _roulette(_roulette_probabilities(costs), 2 * n_pairs, rng)
        pa, pb = pop[parents[:n_pairs]], pop[parents[n_pairs:]]
        mask = _crossover_masks(crossover, n_pairs, length, crossover_rate, rng)
        children = np.concatenate([np.where(mask, pa, pb), np.where(mask, pb, pa)])
        children = children[:n_children]
        mutate = rng.random(n_children) < mutation_rate
        flip_at = rng.integers(0, length, size=n_children)
        children[child_rows[mutate], flip_at[mutate]] ^= True

        child_x = codec.decode(children)
        child_costs = _evaluate(objective, child_x)
        nfev += n_children
        pop = np.concatenate([pop[elite_idx], children])
        xs = np.concatenate([xs[elite_idx], child_x])
        costs = np.concatenate([costs[elite_idx], child_costs])

        i = int(np.argmin(child_costs))
        if child_costs[i] < best_cost:
            best_x, best_cost = child_x[i].copy(), float(child_costs[i])
            last_improved = generation

    nit = generation + 1
    success = status in (STATUS_TARGET, STATUS_STALLED) and math.isfinite(best_cost)
    if not math.isfinite(best_cost):
        message += " No candidate had a finite cost."
    hist = history[:nit].copy()
    hist.setflags(write=False)
    best_x.setflags(write=False)
    return GAResult(
        x=best_x,
        fun=best_cost,
        nfev=nfev,
        nit=nit,
        success=success,
        status=status,
        message=message,
        history=hist,
        population_size=population,
    )
