"""Fit records: the plain, picklable result of one fit on its way from a worker to SQL."""

from __future__ import annotations

import platform
import re
import time
from dataclasses import dataclass, field
from datetime import datetime
from importlib import import_module
from types import ModuleType
from typing import Any

import numpy as np

from .codec import json_key, jsonable, signature_bytes
from .models import Experiment, utcnow

#: Keys of ``FitResult.to_dict()`` that have their own column (the rest go to ``metrics``).
_COLUMNS = {"model", "params", "eof", "config", "runtime_s", "nfev", "success", "message",
            "signature", "signature_space", "fit_kwargs", "provenance"}


def load_core(name: str = "shapelib") -> ModuleType:
    """The module implementing the core contract (``fit``, ``load_points_info``, ...)."""
    return import_module(name)


def dedup_key(*, model: str, seed: int | None, options: dict[str, Any],
              space: str | None = None) -> str:
    """Identity of a requested fit: same points + same key = already stored.

    ``space`` (a signature space asked for explicitly) enters only when given, so the keys of
    fits stored in their default space are unchanged.
    """
    key: dict[str, Any] = {"model": model, "seed": seed, "options": options}
    if space is not None:
        key["space"] = space
    return json_key(key)


def default_model(dim: int) -> str:
    """The plain model of a ``dim``-D point cloud."""
    return "superquadric" if dim == 3 else "superellipse"


def _space_version(core: ModuleType, space: str) -> int:
    spaces_fn = getattr(core, "signature_spaces", None)
    if spaces_fn is not None:
        info = spaces_fn().get(space)
        if info is not None and "version" in info:
            return int(info["version"])
    m = re.search(r"-v(\d+)$", space)
    return int(m.group(1)) if m else 1


def _versions(core: ModuleType, res: Any, config: dict[str, Any]) -> dict[str, Any]:
    """The fit's provenance (versions, git revision, platform, kernels) as the core gives
    it; older cores kept the versions in ``config["versions"]``."""
    prov = getattr(res, "provenance", None)
    if isinstance(prov, dict) and prov:
        return jsonable(dict(prov))
    if isinstance(config.get("versions"), dict):
        return dict(config["versions"])
    import scipy

    return {"shapelib": getattr(core, "__version__", "?"), "numpy": np.__version__,
            "scipy": scipy.__version__}


@dataclass
class FitRecord:
    """Everything an ``experiments`` row stores about one fit (signature as float32 bytes)."""

    model: str
    dedup_key: str | None
    fit_kwargs: dict[str, Any]
    config: dict[str, Any]
    seed: int | None
    versions: dict[str, Any]
    host: str
    started_at: datetime
    finished_at: datetime
    runtime_s: float
    nfev: int | None
    status: str
    success: bool
    message: str
    params: dict[str, Any]
    eof: float | None
    metrics: dict[str, Any]
    signature: bytes
    signature_space: str
    signature_version: int
    signature_dim: int
    uid: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def row(self, *, scan_id: int, rerun_of: int | None = None) -> dict[str, Any]:
        """The column values of a new ``experiments`` row for this record (``id`` and
        ``created_at`` are left to the database and the column default)."""
        import uuid

        return {
            "uid": self.uid or uuid.uuid4().hex, "scan_id": scan_id, "rerun_of": rerun_of,
            "model": self.model, "dedup_key": self.dedup_key, "fit_kwargs": self.fit_kwargs,
            "config": self.config, "seed": self.seed, "versions": self.versions,
            "host": self.host, "started_at": self.started_at, "finished_at": self.finished_at,
            "runtime_s": self.runtime_s, "nfev": self.nfev, "status": self.status,
            "success": self.success, "message": self.message, "params": self.params,
            "eof": self.eof, "metrics": self.metrics, "signature": self.signature,
            "signature_space": self.signature_space,
            "signature_version": self.signature_version, "signature_dim": self.signature_dim,
        }

    def to_experiment(self, *, scan_id: int, rerun_of: int | None = None) -> Experiment:
        """A new ORM row for this record."""
        return Experiment(**self.row(scan_id=scan_id, rerun_of=rerun_of))


def signature_in(core: ModuleType, res: Any, space: str | None = None) -> tuple[np.ndarray, str]:
    """(signature float32, space) of a fit result, in ``space`` or the result's own.

    A stored space that is no longer the core's default (``superquadric-3d-v1`` after v2
    became the default) is computed with ``core.signature_vector(res, space=...)``, so reruns
    and queries of old fits stay in their space.  Raises ``ValueError`` when the core cannot
    give that space (the core's own error, a ``ShapelibError``, when the fit cannot be
    described in it).
    """
    native = str(res.signature_space)
    if space is None or space == native:
        return np.asarray(res.signature, dtype=np.float32).ravel(), native
    fn = getattr(core, "signature_vector", None)
    if fn is None:
        raise ValueError(f"the fit gives signature space {native!r}, not {space!r}")
    return np.asarray(fn(res, space=space), dtype=np.float32).ravel(), space


def params_dict(res: Any, d: dict[str, Any] | None = None) -> dict[str, Any]:
    """The ``params`` column of a fit result: its parameters' dict, or for a multi-part fit
    (``model="parts"``) ``{"parts": [{"params", "point_share", "volume_share", "eof"}...]}``
    (each part's own fit record and point indices are not stored)."""
    if getattr(res, "model", None) == "parts":
        parts = (d or res.to_dict())["parts"]
        return {"parts": [{k: p[k] for k in ("params", "point_share", "volume_share", "eof")}
                          for p in parts]}
    return jsonable(res.params.to_dict() if hasattr(res.params, "to_dict") else res.params)


#: Keys of a stored ``config`` that are not arguments of ``core.fit`` (older cores kept the
#: library versions there).
_NOT_ARGUMENTS = frozenset({"versions"})


def replay_kwargs(config: dict[str, Any] | None, fit_kwargs: dict[str, Any] | None
                  ) -> dict[str, Any]:
    """The keyword arguments a rerun passes to ``core.fit``: the stored resolved recipe
    (``config``, every choice the original pipeline made), or the requested ``fit_kwargs``
    of a row that has no config."""
    if config:
        return {k: v for k, v in config.items() if k not in _NOT_ARGUMENTS}
    return dict(fit_kwargs or {})


def run_fit(core: ModuleType, points: np.ndarray, *, kwargs: dict[str, Any],
            key: str | None, space: str | None = None,
            space_map: dict[str, str] | None = None) -> FitRecord:
    """Fit ``points`` with ``core.fit(points, **kwargs)`` and describe the result.

    ``space``: store the signature in this space instead of the fit's default one (reruns of
    fits stored in an older space).  ``space_map``: where ``space`` is not given, the space
    to store instead of the fit's own, by the fit's own (a library keeps its version of a
    space, :func:`index.query.library_spaces`).  Raises whatever the core raises
    (``ShapelibError`` for input it cannot fit).
    """
    started = utcnow()
    t0 = time.perf_counter()
    res = core.fit(points, **kwargs)
    wall = time.perf_counter() - t0
    finished = utcnow()
    d = jsonable(res.to_dict())
    config = d.get("config") or jsonable(getattr(res, "config", {}))
    fit_kwargs = jsonable(getattr(res, "fit_kwargs", None) or kwargs)
    if space is None and space_map:
        space = space_map.get(str(res.signature_space))
    sig, space = signature_in(core, res, space)
    metrics = {k: v for k, v in d.items() if k not in _COLUMNS and k != "parts"}
    inliers = getattr(res, "inliers", None)
    if inliers is not None:
        inl = np.asarray(inliers, bool)
        metrics["n_inliers"] = int(inl.sum())
        metrics["inlier_fraction"] = float(inl.mean()) if inl.size else 0.0
    metrics["wall_s"] = wall
    eof = d.get("eof", getattr(res, "eof", None))
    success = bool(getattr(res, "success", True))
    return FitRecord(
        model=str(d.get("model", kwargs.get("model"))), dedup_key=key, fit_kwargs=fit_kwargs,
        config=config, seed=fit_kwargs.get("seed", kwargs.get("seed")),
        versions=_versions(core, res, config), host=platform.node(), started_at=started,
        finished_at=finished, runtime_s=float(getattr(res, "runtime_s", wall)),
        nfev=None if getattr(res, "nfev", None) is None else int(res.nfev),
        status="ok" if success else "not_converged", success=success,
        message=str(getattr(res, "message", "")),
        params=jsonable(params_dict(res, d)),
        eof=None if eof is None else float(eof), metrics=metrics,
        signature=signature_bytes(sig), signature_space=space,
        signature_version=_space_version(core, space), signature_dim=int(sig.size),
    )
