"""A tiny stand-in for the shapelib core contract, so storage tests run fast and alone.

Signature: sorted principal spreads and the mean radius of the centred cloud (rotation and
translation invariant); ``delay`` (seconds) makes fits slow for the crash tests;
``report_pid=True`` records the fitting process in the config (scale-out tests).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__version__ = "0.0.0+fake"


class ShapelibError(ValueError):
    """Fake core error."""

    status = 422


def signature_spaces() -> dict[str, dict[str, Any]]:
    return {
        "fake-3d-v1": {"dim": 4, "version": 1, "model": "superquadric", "components": [],
                       "description": "fake"},
        "fake-2d-v1": {"dim": 3, "version": 1, "model": "superellipse", "components": [],
                       "description": "fake"},
    }


def _subsample(a: np.ndarray, n_samples: int, seed: int) -> np.ndarray:
    if len(a) > n_samples:
        idx = np.sort(np.random.default_rng(seed).choice(len(a), n_samples, replace=False))
        a = a[idx]
    return a


def load_points_info(path: str, n_samples: int = 4096, seed: int = 0):
    p = Path(path)
    if not p.is_file():
        raise ShapelibError(f"{p}: no such file")
    try:
        if p.suffix == ".npy":
            a = np.load(p, allow_pickle=False)
        elif p.suffix in (".xyz", ".txt", ".csv"):
            a = np.loadtxt(p, delimiter="," if p.suffix == ".csv" else None, ndmin=2)
        else:
            raise ShapelibError(f"{p.name}: unsupported format")
    except ValueError as exc:
        raise ShapelibError(f"{p.name}: cannot parse ({exc})") from None
    a = np.asarray(a, dtype=float)
    if a.ndim != 2 or a.shape[1] not in (2, 3):
        raise ShapelibError(f"{p.name}: expected (n, 2|3) points, got {a.shape}")
    a = _subsample(a, n_samples, seed)
    return a, {"source": str(p), "format": p.suffix.lstrip("."), "kind": "points",
               "n_samples": len(a), "seed": seed}


@dataclass(frozen=True)
class _Params:
    spread: tuple[float, ...]
    centre: tuple[float, ...]

    def to_dict(self) -> dict[str, Any]:
        return {"spread": list(self.spread), "centre": list(self.centre)}


@dataclass(frozen=True)
class FakeResult:
    model: str
    params: _Params
    eof: float
    signature: np.ndarray
    signature_space: str
    fit_kwargs: dict[str, Any]
    n_points: int
    runtime_s: float
    inliers: np.ndarray
    success: bool = True
    message: str = "converged"
    nfev: int = 1
    config: dict[str, Any] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"model": self.model, "dim": len(self.params.spread),
                "params": self.params.to_dict(), "eof": self.eof, "volume": 1.0,
                "n_points": self.n_points, "runtime_s": self.runtime_s, "config": self.config}


def fit(points: Any, model: str = "superquadric", seed: int = 0, **options: Any) -> FakeResult:
    t0 = time.perf_counter()
    a = np.asarray(points, dtype=float)
    if a.ndim != 2 or a.shape[1] not in (2, 3) or len(a) < 8:
        raise ShapelibError(f"points must be (n>=8, 2|3), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ShapelibError("points contain NaN or inf")
    if options.get("delay"):
        time.sleep(float(options["delay"]))
    progress = options.pop("progress", None)
    for level in range(int(options.get("levels", 0))):  # what a progressive fit reports
        if progress is not None:
            progress({"control_points": level + 1, "eof": 1.0 / (level + 1), "nfev": 10})
    config_extra = {"pid": os.getpid()} if options.get("report_pid") else {}
    c = a.mean(axis=0)
    x = a - c
    spread = np.sqrt(np.sort(np.linalg.eigvalsh(np.cov(x.T)))[::-1])
    radius = float(np.linalg.norm(x, axis=1).mean())
    sig = np.concatenate([spread, [radius]]).astype(np.float32)
    d = a.shape[1]
    kwargs = {"model": model, "seed": seed, **options}
    return FakeResult(
        model=model, params=_Params(tuple(spread.tolist()), tuple(c.tolist())),
        eof=float(np.std(np.linalg.norm(x, axis=1))), signature=sig,
        signature_space=f"fake-{d}d-v1", fit_kwargs=kwargs, n_points=len(a),
        runtime_s=time.perf_counter() - t0, inliers=np.ones(len(a), bool),
        config={"model": model, "seed": seed, **options, **config_extra},
        provenance={"shapelib": __version__, "numpy": np.__version__},
    )


def generate(n: int = 500, size=(1.0, 2.0, 3.0), seed: int = 0, **_: Any) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.standard_normal((n, len(size))) * np.asarray(size)
