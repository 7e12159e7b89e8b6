"""The fast paths of the start machinery agree with their plain references bit for bit.

``proper_batch`` (one batched svd/det for a stack of frames), ``log_so3`` on Python floats
and :func:`~shapelib.fit_starts.distinct` over near pairs only were introduced for speed
(issue #12, the PSB CPU floor); a fit replays bit for bit only if they change no value.  Each
is checked against a straightforward reference written here (the earlier code), on
hypothesis-drawn inputs including the near-identity, near-pi and reflected cases.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from shapelib.fit_starts import distinct
from shapelib.rotation import exp_so3, exp_so3_batch, log_so3, proper, proper_batch

SEEDS = st.integers(0, 2**32 - 1)


def _log_so3_reference(r: np.ndarray) -> np.ndarray:
    """The numpy form of log_so3 (trace, clip and arccos on numpy scalars)."""
    cos = np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0)
    th = float(np.arccos(cos))
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    if th < 1e-8:
        return 0.5 * w
    if np.pi - th < 1e-6:
        m = (r + np.eye(3)) / 2.0
        i = int(np.argmax(np.diag(m)))
        axis = m[:, i] / np.sqrt(max(m[i, i], 1e-300))
        if np.dot(axis, w) < 0:
            axis = -axis
        return axis * th
    return w * (th / (2.0 * np.sin(th)))


def _rotations(seed: int, n: int) -> list[np.ndarray]:
    """Generic rotations, rotations within 1e-17..1e-6 of the identity and of a half turn."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        if k % 3 == 0:
            out.append(proper(np.eye(3) + rng.normal(0, 10 ** rng.uniform(-17, -6), (3, 3))))
        elif k % 3 == 1:
            v = rng.normal(size=3)
            out.append(exp_so3(v / np.linalg.norm(v) * (np.pi - 10 ** rng.uniform(-9, -3))))
        else:
            out.append(proper(rng.normal(size=(3, 3))))
    return out


@settings(max_examples=40, deadline=None)
@given(SEEDS)
def test_log_so3_matches_the_numpy_reference_bit_for_bit(seed):
    for r in _rotations(seed, 12):
        np.testing.assert_array_equal(log_so3(r), _log_so3_reference(r))


@settings(max_examples=40, deadline=None)
@given(SEEDS, st.sampled_from([2, 3]), st.integers(1, 16))
def test_proper_batch_equals_proper_per_matrix(seed, d, k):
    rng = np.random.default_rng(seed)
    stack = rng.normal(size=(k, d, d))
    stack[0] = -stack[0] if np.linalg.det(stack[0]) > 0 else stack[0]  # a reflection too
    got = proper_batch(stack)
    for m, g in zip(stack, got, strict=True):
        np.testing.assert_array_equal(g, proper(m))
        assert np.linalg.det(g) > 0


def _distinct_reference(th, r0s, order, dim, tol=0.02):
    """The dense form of distinct(): every pair's shape and rotation, then the greedy pass."""
    d = dim
    rot = r0s @ exp_so3_batch(th[:, 5:8])[0]
    shape = np.concatenate([th[:, :d + 2], th[:, -d:]], axis=1)
    near = np.max(np.abs(shape[:, None, :] - shape[None, :, :]), axis=2) < tol
    rel = np.abs(np.swapaxes(rot, 1, 2)[:, None] @ rot[None, :]) - np.eye(dim)
    same = near & (np.sqrt(np.sum(rel * rel, axis=(2, 3))) < 5 * tol)
    kept: list[int] = []
    for i in order.tolist():
        if not any(same[i, j] for j in kept):
            kept.append(i)
    return kept


@settings(max_examples=60, deadline=None)
@given(SEEDS, st.integers(1, 40))
def test_distinct_matches_the_dense_reference(seed, k):
    # clusters of near-copies (so that many pairs are near in shape, some also in rotation)
    rng = np.random.default_rng(seed)
    base = rng.normal(0, 0.3, (max(1, k // 4), 11))
    th = base[rng.integers(0, len(base), k)] + rng.normal(0, 10 ** rng.uniform(-3, -1.5),
                                                          (k, 11))
    r0s = np.stack([proper(rng.normal(size=(3, 3))) if rng.random() < 0.3 else np.eye(3)
                    for _ in range(k)])
    order = rng.permutation(k)
    assert distinct(th, r0s, order, 3).tolist() == _distinct_reference(th, r0s, order, 3)
