"""Derive the constants of the ``extended-2d-v2`` signature space (no labels are used).

Run from the repository root (needs ``../shared/data/outlines``; a few minutes on one core,
``--cache DIR`` keeps the fits, shared with ``bench_signature.py --cache``)::

    python tests/bench/calibrate_outline.py [--cache /tmp/fits] [--split-check]

It writes ``shapelib/_signature_outline.py``; the result is deterministic (fixed seeds).

What it computes
----------------
From the extended fits (``shapelib.fit(outline, model="extended", seed=0)``) of the 968
Momocs outlines and of two resampled copies of every fourth outline (indices 0, 4, 8, ... of
each file; ``bench_signature.resampling_pairs`` with seed 777: equal arc-length resampling,
1 % noise, random pose and start; the stability benchmark uses other outlines and seed 2026):

* ``EVEN_AXIS``: the leading eigenvector of the second moment of the curve's even harmonics
  over the outlines (unchanged by their sign flip), largest entry positive.
* ``TAU``: three times the median resampling jitter of ``|f|`` (``f`` the even harmonics
  along ``EVEN_AXIS``) over the pairs: the soft sign ``tanh(f / TAU)`` is +-1 wherever the
  sign of ``f`` is beyond doubt.
* ``OFFSET``: the mean of every raw exponent and curve entry over the outlines; ``SPREAD``:
  per level one number, the level's RMS spread (square root of its total variance) divided
  by the coarse level's (``superellipse-2d-v1``'s standardised coarse block) and by the
  level's share (curve 1, exponent ``EXPONENT_SHARE``).

The class labels are never read.  ``EXPONENT_SHARE``, ``EFD_ORDER`` and the factor of
``TAU`` were chosen by looking at Momocs retrieval (in sample), so ``--split-check`` also
calibrates on the even-indexed outlines of each file and scores the odd ones against EFD.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_signature as bs  # noqa: E402
from calibrate_signature import _fmt  # noqa: E402

from shapelib.signature import outline as ol  # noqa: E402
from shapelib.signature import representative  # noqa: E402
from shapelib.signature.constants import _COARSE_OFFSET, _COARSE_SPREAD  # noqa: E402
from shapelib.signature.moments import _coarse_raw_2d  # noqa: E402

OUT = REPO / "shapelib" / "_signature_outline.py"
PAIRS_SEED, PAIRS_OFFSET = 777, 0
EXPONENT_SHARE = 0.1
TAU_FACTOR = 3.0


def _fits(clouds: list[np.ndarray], jobs: int) -> list[Any]:
    res = bs.fit_all(clouds, jobs, model="extended")
    bad = bs._crashes(res)
    if bad:
        raise SystemExit(f"{len(bad)} calibration fits raised: {bad[0]}")
    return res


def blocks(results: list[Any]) -> dict[str, np.ndarray]:
    """Per fit: standardised coarse (4,), raw exponent level (11,), curve coefficients
    (EFD_ORDER, 4) with the whole-half-turn sign fixed."""
    def coarse(params: Any) -> np.ndarray:  # superellipse-2d-v1's coarse block, standardised
        rep = representative(params)
        return (_coarse_raw_2d(rep.size, rep.eps) - _COARSE_OFFSET[2]) / _COARSE_SPREAD[2]

    return {"coarse": np.stack([coarse(r.params) for r in results]),
            "exponent": np.stack([ol.exponent_level(r.params) for r in results]),
            "efd": np.stack([ol.curve_efd(r.params) for r in results])}


def curve_entries(efd: np.ndarray, axis: np.ndarray, tau: float) -> np.ndarray:
    """The raw curve level (n, 4 order - 3) of coefficients (n, order, 4)."""
    c = np.array(efd, copy=True)
    f = c[:, 1::2].reshape(len(c), -1) @ axis
    c[:, 1::2] *= np.tanh(f / tau)[:, None, None]
    return c.reshape(len(c), -1)[:, 3:]


def calibrate(x: dict[str, np.ndarray], a: dict[str, np.ndarray], b: dict[str, np.ndarray]
              ) -> dict[str, Any]:
    """Constants from the outlines' blocks ``x`` and the resampled pairs' ``a``, ``b``."""
    even = x["efd"][:, 1::2].reshape(len(x["efd"]), -1)
    axis = np.linalg.eigh(even.T @ even)[1][:, -1]
    axis = axis * np.sign(axis[np.argmax(np.abs(axis))])
    fa = a["efd"][:, 1::2].reshape(len(a["efd"]), -1) @ axis
    fb = b["efd"][:, 1::2].reshape(len(b["efd"]), -1) @ axis
    tau = TAU_FACTOR * float(np.median(np.abs(np.abs(fa) - np.abs(fb))))
    ex, cv = x["exponent"], curve_entries(x["efd"], axis, tau)
    rms = {k: float(np.sqrt(v.var(axis=0).sum())) for k, v in
           (("coarse", x["coarse"]), ("exponent", ex), ("curve", cv))}
    spread = np.concatenate([
        np.full(ex.shape[1], rms["exponent"] / (EXPONENT_SHARE * rms["coarse"])),
        np.full(cv.shape[1], rms["curve"] / rms["coarse"])])
    return {"even_axis": axis, "tau": tau, "offset": np.concatenate([ex.mean(0), cv.mean(0)]),
            "spread": spread, "rms": rms}


def vectors(c: dict[str, Any], x: dict[str, np.ndarray]) -> np.ndarray:
    """The space's vectors of blocks ``x`` under constants ``c`` (as the space builds them)."""
    raw = np.concatenate([x["exponent"], curve_entries(x["efd"], c["even_axis"], c["tau"])],
                         axis=1)
    return np.concatenate([x["coarse"], (raw - c["offset"]) / c["spread"]], axis=1)


def _take(x: dict[str, np.ndarray], idx: np.ndarray) -> dict[str, np.ndarray]:
    return {k: v[idx] for k, v in x.items()}


def split_check(sets: list[Any], xs: list[dict[str, np.ndarray]], a: dict[str, np.ndarray],
                b: dict[str, np.ndarray]) -> dict[str, Any]:
    """Calibrate on the even-indexed outlines of each file (the pairs are all even-indexed),
    score the odd ones of each file against EFD on the same outlines."""
    even = {k: np.concatenate([x[k][0::2] for x in xs]) for k in xs[0]}
    c = calibrate(even, a, b)
    out: dict[str, Any] = {}
    for (stem, outl, lab), x in zip(sets, xs, strict=True):
        odd = np.arange(1, len(lab), 2)
        lo = [lab[i] for i in odd]
        efd = np.stack([bs.efd_descriptor(outl[i]) for i in odd])
        out[stem] = {"extended-2d-v2": bs.retrieval_scores(
            bs.pairwise(vectors(c, _take(x, odd))), lo),
            "EFD (10 harmonics)": bs.retrieval_scores(bs.pairwise(efd), lo)}
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", default="", help="directory for pickled fits (reused)")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--split-check", action="store_true",
                    help="also calibrate on half the outlines and score the other half")
    args = ap.parse_args(argv)
    bs.CACHE = Path(args.cache) if args.cache else None
    sets = bs.load_outlines()
    xs, pa, pb = [], [], []
    for _stem, outl, _lab in sets:
        xs.append(blocks(_fits(outl, args.jobs)))
        _, clouds = bs.resampling_pairs(outl, PAIRS_SEED, bs.STABILITY_STEP, PAIRS_OFFSET)
        h = blocks(_fits(clouds, args.jobs))
        pa.append(_take(h, np.arange(0, len(clouds), 2)))
        pb.append(_take(h, np.arange(1, len(clouds), 2)))
    cat = {k: np.concatenate([x[k] for x in xs]) for k in xs[0]}
    a = {k: np.concatenate([x[k] for x in pa]) for k in pa[0]}
    b = {k: np.concatenate([x[k] for x in pb]) for k in pb[0]}
    c = calibrate(cat, a, b)
    n_out, n_pairs = len(cat["coarse"]), len(a["coarse"])
    text = (
        '"""Constants of the ``extended-2d-v2`` exponent and curve levels (generated, do not '
        'edit).\n\n'
        "Written by ``tests/bench/calibrate_outline.py`` (see its docstring) from the extended "
        f"fits of\n{n_out} Momocs outlines and {n_pairs} resampled pairs; entry order as\n"
        ":func:`shapelib.signature.outline.outline_raw`.\n"
        '"""\n\nimport numpy as np\n\n'
        "#: Direction of the curve's even harmonics that fixes their sign (unit vector).\n"
        f"EVEN_AXIS = {_fmt(c['even_axis'])}\n"
        "#: Scale of the soft sign tanh(f / TAU) of the even harmonics.\n"
        f"TAU = {c['tau']:.10g}\n"
        "#: Mean of each raw exponent and curve entry over the outlines.\n"
        f"OFFSET = {_fmt(c['offset'])}\n"
        "#: Spread of each entry: one number per level (its RMS spread over the outlines "
        "divided by\n#: the coarse level's and by the level's share).\n"
        f"SPREAD = {_fmt(c['spread'])}\n"
    )
    OUT.write_text(text)
    print(f"wrote {OUT.relative_to(REPO)}; tau {c['tau']:.4g}; level RMS spreads "
          + ", ".join(f"{k} {v:.4g}" for k, v in c["rms"].items()))
    if args.split_check:
        for stem, v in split_check(sets, xs, a, b).items():
            s, e = v["extended-2d-v2"], v["EFD (10 harmonics)"]
            print(f"  {stem:9s} odd half: extended-2d-v2 NN {s['nn']:.3f} FT {s['ft']:.3f}"
                  f" | EFD NN {e['nn']:.3f} FT {e['ft']:.3f}")


if __name__ == "__main__":
    main()
