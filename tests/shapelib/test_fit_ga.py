"""Tests of :mod:`shapelib.fit_ga` (genetic-algorithm minimiser)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize

from shapelib.errors import InvalidParameterError
from shapelib.fit_ga import (
    CROSSOVER_KINDS,
    GAResult,
    _Codec,
    _roulette_probabilities,
    ga_minimize,
)


def rastrigin(x: np.ndarray) -> np.ndarray:
    """(P, n) -> (P,); global minimum 0 at the origin, a local minimum at every integer point."""
    return 10.0 * x.shape[1] + np.sum(x**2 - 10.0 * np.cos(2.0 * np.pi * x), axis=1)


def sphere_at(centre: np.ndarray):
    def f(x: np.ndarray) -> np.ndarray:
        return np.sum((x - centre) ** 2, axis=1)

    return f


class Recorder:
    """Wraps an objective and keeps every input batch and output."""

    def __init__(self, fn):
        self.fn = fn
        self.inputs: list[np.ndarray] = []
        self.outputs: list[np.ndarray] = []

    def __call__(self, x: np.ndarray) -> np.ndarray:
        self.inputs.append(x.copy())
        out = np.asarray(self.fn(x), dtype=float)
        self.outputs.append(out.copy())
        return out


RAS_LO, RAS_HI = -5.12, 5.12


# ---------------------------------------------------------------------------------------------
# finding optima


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rastrigin_global_minimum_where_local_optimiser_fails(seed):
    d = 3
    lower, upper = np.full(d, RAS_LO), np.full(d, RAS_HI)
    bad_start = np.array([3.1, -4.0, 2.2])

    def scalar(v):
        return float(rastrigin(v[None])[0])

    local = minimize(
        scalar, bad_start, method="L-BFGS-B", bounds=list(zip(lower, upper, strict=True))
    )
    assert local.fun > 1.0  # stuck in a local minimum far from the origin

    res = ga_minimize(
        rastrigin,
        lower,
        upper,
        population=128,
        generations=200,
        mutation_rate=0.5,
        stall_generations=None,
        seed=seed,
        x0=bad_start,
    )
    assert isinstance(res, GAResult)
    assert res.fun < 1e-2
    assert np.max(np.abs(res.x)) < 1e-2
    assert res.fun == pytest.approx(rastrigin(res.x[None])[0], abs=0.0)


def test_rastrigin_2d_default_settings():
    res = ga_minimize(rastrigin, [RAS_LO] * 2, [RAS_HI] * 2, seed=0)
    assert res.fun < 1e-2
    assert np.allclose(res.x, 0.0, atol=1e-2)
    assert res.success
    assert "did not improve" in res.message


def test_sphere_10d_gets_close():
    centre = np.linspace(-3.0, 3.0, 10)
    res = ga_minimize(
        sphere_at(centre),
        np.full(10, -5.0),
        np.full(10, 5.0),
        generations=300,
        mutation_rate=0.5,
        crossover="uniform",
        stall_generations=None,
        seed=3,
    )
    assert res.fun < 0.05
    assert np.max(np.abs(res.x - centre)) < 0.15
    assert res.nit == 300
    assert not res.success and "Maximum number of generations" in res.message


# ---------------------------------------------------------------------------------------------
# determinism


def _run(seed, **kw):
    return ga_minimize(rastrigin, [RAS_LO] * 3, [RAS_HI] * 3, generations=40, seed=seed, **kw)


def test_same_seed_is_bit_identical():
    a, b = _run(7), _run(7)
    assert a.x.tobytes() == b.x.tobytes()
    assert a.fun == b.fun and a.nfev == b.nfev and a.nit == b.nit
    assert a.history.tobytes() == b.history.tobytes()
    rec_a, rec_b = Recorder(rastrigin), Recorder(rastrigin)
    ga_minimize(rec_a, [RAS_LO] * 3, [RAS_HI] * 3, generations=10, seed=7)
    ga_minimize(rec_b, [RAS_LO] * 3, [RAS_HI] * 3, generations=10, seed=7)
    assert all(np.array_equal(p, q) for p, q in zip(rec_a.inputs, rec_b.inputs, strict=True))


def test_different_seed_differs():
    rec_a, rec_b = Recorder(rastrigin), Recorder(rastrigin)
    ga_minimize(rec_a, [RAS_LO] * 3, [RAS_HI] * 3, generations=5, seed=1)
    ga_minimize(rec_b, [RAS_LO] * 3, [RAS_HI] * 3, generations=5, seed=2)
    assert not np.array_equal(rec_a.inputs[0], rec_b.inputs[0])
    assert _run(1).history.tobytes() != _run(2).history.tobytes()


# ---------------------------------------------------------------------------------------------
# operators, elitism, stopping


@pytest.mark.parametrize("kind", CROSSOVER_KINDS)
def test_each_crossover_kind_optimises(kind):
    centre = np.array([1.5, -2.0, 0.5, 3.0])
    f = sphere_at(centre)
    lower, upper = np.full(4, -5.0), np.full(4, 5.0)
    res = ga_minimize(f, lower, upper, crossover=kind, mutation_rate=0.5, seed=0)
    first = ga_minimize(f, lower, upper, crossover=kind, generations=1, seed=0)
    assert res.fun < 0.05
    assert res.fun < first.fun / 20  # it really improved on the random initial population


@pytest.mark.parametrize("kind", CROSSOVER_KINDS)
def test_crossover_only_mixes_parent_bits(kind):
    # With mutation off, bits at a column can only come from the population: if every
    # individual starts with gene 0 at the lower bound (all-zero code), children keep it.
    n = 3
    lower, upper = np.zeros(n), np.ones(n)
    rng = np.random.default_rng(0)
    x0 = np.column_stack([np.zeros(16), rng.random((16, n - 1))])
    rec = Recorder(lambda x: np.sum(x, axis=1))
    ga_minimize(
        rec,
        lower,
        upper,
        population=16,
        generations=5,
        x0=x0,
        crossover=kind,
        crossover_rate=1.0,
        mutation_rate=0.0,
        elite=1,
        seed=0,
        stall_generations=None,
    )
    allx = np.concatenate(rec.inputs)
    assert np.all(allx[:, 0] == 0.0)
    assert len({tuple(r) for r in np.round(allx, 12)}) > 16  # crossover made new individuals


@pytest.mark.parametrize("elite", [0, 1, 2, 5])
def test_history_is_running_best_and_non_increasing(elite):
    rec = Recorder(rastrigin)
    res = ga_minimize(
        rec,
        [RAS_LO] * 2,
        [RAS_HI] * 2,
        population=20,
        generations=30,
        elite=elite,
        stall_generations=None,
        seed=4,
    )
    assert res.history.shape == (res.nit,) == (30,)
    assert np.all(np.diff(res.history) <= 0.0)
    running = np.minimum.accumulate([out.min() for out in rec.outputs])
    assert np.array_equal(res.history, running)
    # elites are carried over, not re-evaluated
    assert [x.shape[0] for x in rec.inputs] == [20] + [20 - elite] * 29
    assert res.nfev == 20 + 29 * (20 - elite)
    assert res.population_size == 20
    assert res.fun == rastrigin(res.x[None])[0]


def test_elite_survive_unchanged():
    # Population 6, elite 5, mutation always: only one child per generation.  The best cost
    # seen must be the cost of an individual that the objective was actually shown.
    rec = Recorder(rastrigin)
    res = ga_minimize(
        rec,
        [RAS_LO] * 2,
        [RAS_HI] * 2,
        population=6,
        generations=25,
        elite=5,
        mutation_rate=1.0,
        stall_generations=None,
        seed=0,
    )
    allx = np.concatenate(rec.inputs)
    assert any(np.array_equal(res.x, row) for row in allx)
    assert res.nfev == 6 + 24 * 1


def test_elites_are_the_best_and_children_come_from_the_population():
    # No crossover, no mutation: every child is a copy of a roulette-selected member of the
    # current population.  Rebuild the population from what the objective saw (elites = the
    # `elite` lowest costs of the previous population) and check every child is in it and the
    # population best never gets worse.
    population, elite = 8, 3
    rec = Recorder(rastrigin)
    ga_minimize(
        rec,
        [RAS_LO] * 2,
        [RAS_HI] * 2,
        population=population,
        generations=30,
        elite=elite,
        crossover_rate=0.0,
        mutation_rate=0.0,
        stall_generations=None,
        seed=11,
    )
    pop_x, pop_c = rec.inputs[0], rec.outputs[0]
    pop_best = [pop_c.min()]
    for child_x, child_c in zip(rec.inputs[1:], rec.outputs[1:], strict=True):
        assert all((pop_x == row).all(axis=1).any() for row in child_x)
        keep = np.argsort(pop_c, kind="stable")[:elite]
        pop_x = np.concatenate([pop_x[keep], child_x])
        pop_c = np.concatenate([pop_c[keep], child_c])
        pop_best.append(pop_c.min())
    assert np.all(np.diff(pop_best) <= 0.0)


def test_roulette_fitness_transform():
    prob = _roulette_probabilities(np.array([3.0, 1.0, np.inf, np.nan, 2.0, -np.inf]))
    assert prob.sum() == pytest.approx(1.0)
    assert prob[1] > prob[4] > prob[0] > 0.0  # lower cost, higher probability; worst > 0
    assert np.all(prob[[2, 3, 5]] == 0.0)  # infeasible never chosen when others exist
    flat = _roulette_probabilities(np.array([2.0, 2.0, np.inf, 2.0]))
    assert np.allclose(flat, [1 / 3, 1 / 3, 0.0, 1 / 3])
    none = _roulette_probabilities(np.full(4, np.nan))
    assert np.allclose(none, 0.25)


def test_result_arrays_are_read_only():
    res = _run(0)
    with pytest.raises(ValueError):
        res.history[0] = 0.0
    with pytest.raises(ValueError):
        res.x[0] = 0.0
    with pytest.raises(AttributeError):
        res.fun = 0.0  # type: ignore[misc]


def test_stall_stop():
    res = ga_minimize(lambda x: np.zeros(x.shape[0]), [0.0], [1.0], stall_generations=5, seed=0)
    assert res.nit == 6  # generation 0 sets the best, generations 1..5 do not improve it
    assert res.success and "did not improve for 5 generations" in res.message


def test_target_stop():
    res = ga_minimize(rastrigin, [RAS_LO] * 2, [RAS_HI] * 2, target=5.0, seed=0)
    assert res.fun <= 5.0
    assert np.all(res.history[:-1] > 5.0)
    assert res.success and "target" in res.message


def test_callback_called_every_generation_and_can_stop():
    calls = []

    def cb(gen, best_x, best_cost):
        calls.append((gen, best_x.copy(), best_cost))
        return gen == 7

    res = ga_minimize(rastrigin, [RAS_LO] * 2, [RAS_HI] * 2, callback=cb, seed=0)
    assert [c[0] for c in calls] == list(range(8))
    assert res.nit == 8 and not res.success and "Callback" in res.message
    assert [c[2] for c in calls] == list(res.history)
    assert np.array_equal(calls[-1][1], res.x)


# ---------------------------------------------------------------------------------------------
# bounds, infeasible costs, seeding


def test_bounds_respected_and_reached():
    # -0.3 + (0.9 - -0.3) != 0.9 in float64: the decoder must still hit the ends exactly
    lower, upper = np.array([-2.0, 10.0, 0.1, -0.3]), np.array([-1.0, 1e4, 0.7, 0.9])
    rec = Recorder(lambda x: -np.sum(x, axis=1))  # optimum at the upper corner
    res = ga_minimize(rec, lower, upper, bits=8, x0=np.vstack([lower, upper]), seed=0)
    allx = np.concatenate(rec.inputs)
    assert np.all(allx >= lower) and np.all(allx <= upper)
    assert np.array_equal(allx[0], lower) and np.array_equal(allx[1], upper)  # exact ends
    assert np.array_equal(res.x, upper)


def test_inf_and_nan_costs_are_worst():
    # Infeasible where x0 + x1 > 0 (inf) or x0 < -3 (nan); optimum of the feasible part is
    # on the line x0 + x1 = 0, far from the unconstrained minimum at (2, 2).
    def f(x):
        c = np.sum((x - 2.0) ** 2, axis=1)
        c[x[:, 0] + x[:, 1] > 0] = np.inf
        c[x[:, 0] < -3] = np.nan
        return c

    res = ga_minimize(f, [-5.0, -5.0], [5.0, 5.0], mutation_rate=0.5, seed=0)
    assert np.isfinite(res.fun)
    assert res.x[0] + res.x[1] <= 0 and res.x[0] >= -3
    assert res.fun == pytest.approx(8.0, abs=0.1)  # (0,0) is the feasible point nearest (2,2)
    assert np.isfinite(res.history[-1])


def test_all_infeasible_reports_failure():
    res = ga_minimize(
        lambda x: np.full(x.shape[0], np.nan),
        [0.0],
        [1.0],
        generations=5,
        stall_generations=None,
        seed=0,
    )
    assert res.fun == np.inf and not res.success
    assert "No candidate had a finite cost" in res.message
    assert res.x.shape == (1,) and 0.0 <= res.x[0] <= 1.0


def test_seeding_the_optimum_returns_it_immediately():
    # bits=16 over [0, 65535] makes the grid the integers, so the optimum is a grid point.
    centre = np.array([1234.0, 40000.0, 7.0])
    lower, upper = np.zeros(3), np.full(3, 65535.0)
    rec = Recorder(sphere_at(centre))
    res = ga_minimize(rec, lower, upper, x0=centre, target=0.0, seed=5)
    assert res.nit == 1 and res.fun == 0.0 and res.success
    assert np.array_equal(res.x, centre)
    assert np.array_equal(rec.inputs[0][0], centre)
    # without a target, elitism keeps it to the end
    res2 = ga_minimize(sphere_at(centre), lower, upper, x0=centre[None], seed=5)
    assert res2.fun == 0.0 and np.array_equal(res2.x, centre)
    assert np.all(res2.history == 0.0)


@pytest.mark.parametrize("bits", [2, 3, 10, 52])
def test_gray_code_round_trip_and_adjacency(bits):
    kmax = 2**bits - 1
    codec = _Codec(np.zeros(1), np.array([float(kmax)]), bits)  # grid = the integers
    if bits <= 10:
        k = np.arange(kmax + 1, dtype=float)
    else:
        k = np.r_[0.0, 1.0, kmax - 1.0, float(kmax), 2.0**40 + 12345.0]
    chrom = codec.encode(k[:, None])
    assert np.array_equal(codec.decode(chrom)[:, 0], k)
    if bits <= 10:  # Gray code: neighbouring grid points differ in exactly one bit
        assert np.all(np.sum(chrom[1:] != chrom[:-1], axis=1) == 1)


def test_x0_snapped_to_grid_and_clipped():
    lower, upper = np.array([0.0, 0.0]), np.array([3.0, 3.0])  # bits=2: grid 0, 1, 2, 3
    rec = Recorder(lambda x: np.sum(x, axis=1))
    x0 = np.array([[1.4, 2.6], [-7.0, 9.0]])
    ga_minimize(rec, lower, upper, bits=2, population=4, generations=1, x0=x0, seed=0)
    assert np.array_equal(rec.inputs[0][:2], [[1.0, 3.0], [0.0, 3.0]])


# ---------------------------------------------------------------------------------------------
# argument checks


_OK = {"objective": rastrigin, "lower": [0.0, 0.0], "upper": [1.0, 1.0]}


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"objective": "not callable"}, "objective"),
        ({"lower": [1.0, 0.0]}, "lower"),
        ({"lower": [0.0, 2.0]}, "lower"),
        ({"lower": [0.0, 0.0, 0.0]}, "lower and upper"),
        ({"upper": [[1.0, 1.0]]}, "upper"),
        ({"upper": [1.0, np.inf]}, "upper"),
        ({"lower": [0.0, np.nan]}, "lower"),
        ({"lower": [-1e308, 0.0], "upper": [1e308, 1.0]}, "upper - lower"),
        ({"lower": []}, "lower"),
        ({"bits": 1}, "bits"),
        ({"bits": 53}, "bits"),
        ({"bits": 8.0}, "bits"),
        ({"bits": True}, "bits"),
        ({"population": 1}, "population"),
        ({"generations": 0}, "generations"),
        ({"crossover": "three-point"}, "crossover"),
        ({"crossover_rate": 1.5}, "crossover_rate"),
        ({"mutation_rate": -0.1}, "mutation_rate"),
        ({"mutation_rate": float("nan")}, "mutation_rate"),
        ({"elite": 64}, "elite"),
        ({"elite": -1}, "elite"),
        ({"population": 4, "elite": 4}, "elite"),
        ({"x0": [0.5, 0.5, 0.5]}, "x0"),
        ({"x0": np.zeros((65, 2))}, "x0"),
        ({"x0": [0.5, np.nan]}, "x0"),
        ({"stall_generations": 0}, "stall_generations"),
        ({"target": float("nan")}, "target"),
        ({"callback": 3}, "callback"),
        ({"seed": "abc"}, "seed"),
    ],
)
def test_bad_arguments_raise_naming_them(kwargs, name):
    args = {**_OK, **kwargs}
    calls = []

    def objective(x):
        calls.append(1)
        return args["objective"](x)

    if callable(args["objective"]):
        args["objective"] = objective
    with pytest.raises(InvalidParameterError, match=name.replace("-", r"\-")):
        ga_minimize(args.pop("objective"), args.pop("lower"), args.pop("upper"), **args)
    assert not calls  # checked before any work


def test_objective_returning_wrong_shape_raises():
    with pytest.raises(InvalidParameterError, match="objective must return"):
        ga_minimize(lambda x: x, [0.0, 0.0], [1.0, 1.0])


def test_invalid_parameter_error_is_a_value_error():
    with pytest.raises(ValueError):
        ga_minimize(rastrigin, [0.0], [1.0], population=0)


# ---------------------------------------------------------------------------------------------
# properties


@st.composite
def boxes(draw):
    """(lower, upper, x0) with lower < upper; ends drawn independently to hit rounding cases."""
    n = draw(st.integers(1, 4))
    ends = st.floats(-1e6, 1e6, allow_subnormal=False)
    a = np.array(draw(st.lists(ends, min_size=n, max_size=n)))
    b = np.array(draw(st.lists(ends, min_size=n, max_size=n)))
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    hi = np.where(hi > lo, hi, np.nextafter(lo, np.inf))
    x0 = np.array(draw(st.lists(st.floats(-2e6, 2e6), min_size=n, max_size=n)))
    return lo, hi, x0


@settings(max_examples=40, deadline=None, derandomize=True, database=None)
@given(
    box=boxes(),
    bits=st.integers(2, 52),
    kind=st.sampled_from(CROSSOVER_KINDS),
    seed=st.integers(0, 2**32 - 1),
)
def test_decoded_genes_always_within_bounds(box, bits, kind, seed):
    lo, hi, x0 = box
    rec = Recorder(lambda x: np.sum(x, axis=1))
    res = ga_minimize(
        rec,
        lo,
        hi,
        bits=bits,
        population=6,
        generations=4,
        crossover=kind,
        mutation_rate=1.0,
        x0=np.vstack([x0, lo, hi]),
        seed=seed,
        stall_generations=None,
    )
    allx = np.concatenate(rec.inputs)
    assert allx.shape[1] == lo.size
    assert np.all(allx >= lo) and np.all(allx <= hi)
    assert np.array_equal(allx[1], lo) and np.array_equal(allx[2], hi)
    assert np.all(res.x >= lo) and np.all(res.x <= hi)
