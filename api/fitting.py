"""Fit services behind the routes: parse fit options from a form, load an upload, fit a
preview, ingest into the store.  Synchronous functions, run in a threadpool or a job thread.
"""

from __future__ import annotations

import inspect
import json
import math
from collections.abc import Callable
from typing import Any

import numpy as np

import shapelib
from index.records import params_dict
from index.worker import fit_points
from shapelib.errors import InvalidParameterError

from . import geometry
from .errors import Invalid, NotAvailable
from .storage import Library

MODELS = ("superquadric", "superellipse", "extended", "parts")
Report = Callable[[dict[str, Any]], None]


#: Deepest nesting of a JSON form field (``meta``, ``options``): real metadata is a few
#: levels deep, and every level costs stack in the parser and in each later encode.
MAX_JSON_DEPTH = 32


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a number JSON allows")


def _finite(text: str) -> float:
    val = float(text)
    if not math.isfinite(val):
        raise ValueError(f"{text[:20]} overflows a float")
    return val


def parse_json_object(text: str | None, what: str) -> dict[str, Any]:
    """A JSON object from a form field (``None``/empty -> ``{}``).

    Refused (422): not an object, ``NaN``/``Infinity`` (standard JSON has no such numbers,
    and a store would silently keep them as null), nesting deeper than
    :data:`MAX_JSON_DEPTH`.
    """
    if text is None or not text.strip():
        return {}
    try:
        obj = json.loads(text, parse_constant=_no_constant, parse_float=_finite)
    except RecursionError:
        raise Invalid(f"{what} is nested more than {MAX_JSON_DEPTH} levels deep") from None
    except ValueError as exc:
        raise Invalid(f"{what} must be a JSON object: {exc}") from None
    if not isinstance(obj, dict):
        raise Invalid(f"{what} must be a JSON object, got {type(obj).__name__}")
    if _depth(obj) > MAX_JSON_DEPTH:
        raise Invalid(f"{what} is nested more than {MAX_JSON_DEPTH} levels deep")
    return obj


def _depth(obj: Any) -> int:
    """Nesting depth of a parsed JSON value (iterative: no recursion limit)."""
    deepest, stack = 0, [(obj, 1)]
    while stack:
        o, d = stack.pop()
        deepest = max(deepest, d)
        if d > MAX_JSON_DEPTH:
            break
        kids = o.values() if isinstance(o, dict) else o if isinstance(o, list) else ()
        stack.extend((k, d + 1) for k in kids if isinstance(k, dict | list))
    return deepest


def parse_control_points(text: str | None) -> list[int] | None:
    """``"6"``, ``"1,10"`` or ``"[1, 10]"`` -> ``[min, max]``."""
    if text is None or not str(text).strip():
        return None
    s = str(text).strip().strip("[]()")
    try:
        vals = [int(v) for v in s.replace(" ", "").split(",") if v]
    except ValueError:
        raise Invalid(f"control_points must be an integer or 'min,max', got {text!r}") from None
    if len(vals) == 1:
        vals = [1, vals[0]]
    if len(vals) != 2 or not 1 <= vals[0] <= vals[1] <= MAX_CONTROL_POINTS:
        raise Invalid(f"control_points needs 1 <= min <= max <= {MAX_CONTROL_POINTS}, "
                      f"got {text!r}")
    return vals


def check_space(space: str | None) -> str | None:
    """``space`` if it names a signature space of the core (``None`` = the fit's own)."""
    if space is None or not space.strip():
        return None
    known = sorted(shapelib.signature_spaces())
    if space not in known:
        raise Invalid(f"space must be one of {', '.join(known)}; got {space!r}")
    return space


#: Budgets a request's ``options`` may ask for (a request is one fit; these keep it to well
#: under the default ``SHAPELIB_FIT_TIMEOUT_S`` on one core): LM evaluations per polish
#: (default 200), GA population and population x generations (default 96 x 150 = 14,400;
#: 200,000 evaluations of the GA's 500-point subsample take ~5 s of one core), extended
#: ``patience`` levels.
MAX_OPTION_NFEV = 5_000
MAX_OPTION_POPULATION = 2_000
MAX_OPTION_GA_EVALUATIONS = 200_000
MAX_OPTION_PATIENCE = 20
MAX_CONTROL_POINTS = 64


def check_option_budgets(opts: dict[str, Any]) -> None:
    """Refuse (422) ``options`` that ask for more work than one request may do."""
    def count(key: str, hi: int, lo: int = 1) -> int | None:
        v = opts.get(key)
        if v is None:
            return None
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise Invalid(f"options.{key} must be an integer between {lo} and {hi:,}, "
                          f"got {v!r}")
        return v

    count("max_nfev", MAX_OPTION_NFEV)
    count("patience", MAX_OPTION_PATIENCE, 0)
    pop = count("population", MAX_OPTION_POPULATION, 2)
    gens = count("generations", MAX_OPTION_GA_EVALUATIONS)
    evals = (pop or 96) * (gens or 150)
    if evals > MAX_OPTION_GA_EVALUATIONS:
        raise Invalid(f"options.population x options.generations is {evals:,}, more than the "
                      f"limit of {MAX_OPTION_GA_EVALUATIONS:,} evaluations per request")
    cp = opts.get("control_points")
    if cp is not None:
        vals = cp if isinstance(cp, list) else [cp]
        if not vals or len(vals) > 2 or any(
                isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= MAX_CONTROL_POINTS
                for v in vals):
            raise Invalid(f"options.control_points must be one or two integers between 1 and "
                          f"{MAX_CONTROL_POINTS}, got {cp!r}")


def fit_request(*, model: str | None, control_points: str | None, seed: int,
                options: str | None) -> dict[str, Any]:
    """The fit part of a job request: ``model`` (or ``None`` = plain by dimension),
    ``options`` (extra keyword arguments of :func:`shapelib.fit`, within the budgets of
    :func:`check_option_budgets`) and ``seed``."""
    if model is not None and model not in MODELS:
        raise Invalid(f"model must be one of {', '.join(MODELS)}, got {model!r}")
    opts = parse_json_object(options, "options")
    check_option_budgets(opts)
    for reserved in ("model", "seed"):
        if reserved in opts:
            raise Invalid(f"options must not contain {reserved!r}; use the {reserved} field")
    cp = parse_control_points(control_points)
    if cp is not None:
        if model != "extended":
            raise Invalid("control_points is only for model=extended")
        opts["control_points"] = cp
    if model == "extended":
        if _extended_fit() is None:
            raise NotAvailable("model=extended is not available on this server")
        opts.setdefault("control_points", [1, 10])
    if seed < 0:
        raise Invalid(f"seed must be >= 0, got {seed}")
    return {"model": model, "options": opts, "seed": int(seed)}


def _extended_fit() -> Any:
    try:
        from shapelib.fit_extended import fit_extended
    except ImportError:
        return None
    return fit_extended


def load_upload(data: bytes, filename: str | None, *, n_samples: int, seed: int,
                max_bytes: int) -> tuple[np.ndarray, dict[str, Any]]:
    """Points and provenance of an uploaded file (meshes are sampled, seeded)."""
    if not filename:
        raise Invalid("the uploaded file needs a file name with an extension (e.g. scan.ply)")
    return shapelib.load_points_bytes(data, filename, n_samples=n_samples, seed=seed,
                                      max_bytes=max_bytes)


def run_fit(points: np.ndarray, req: dict[str, Any], report: Report | None = None,
            library: Library | None = None) -> Any:
    """:func:`shapelib.fit` with the request's model and options; with ``library``, in a
    time-limited child as uploads are (:meth:`api.storage.Library.isolated`).

    When the extended fit accepts a ``progress`` callable it is given one that reports each
    level (EOF, control points, evaluations) as it completes.
    """
    model = req.get("model") or "superquadric"
    kwargs = {**(req.get("options") or {}), "model": model, "seed": int(req.get("seed", 0))}
    on_level = None
    if model == "extended" and report is not None:
        fe = _extended_fit()
        if fe is not None and "progress" in inspect.signature(fe).parameters:
            levels: list[dict[str, Any]] = []

            def on_level(rec: dict[str, Any]) -> None:
                levels.append({k: rec.get(k) for k in ("control_points", "eof", "nfev",
                                                       "rms_radial", "accepted")})
                report({"stage": "fitting", "control_points": rec.get("control_points"),
                        "levels": levels})

    if report is not None:
        report({"stage": "fitting", "model": model, "n_points": int(len(points))})
    if library is None:
        return fit_points("shapelib", points, kwargs, on_level)
    return library.isolated(fit_points, library.core, points, kwargs, report=on_level)


def history_levels(res: Any) -> list[dict[str, Any]]:
    """EOF per level with cumulative evaluations (the progress plot's data)."""
    out, total = [], 0
    for h in getattr(res, "history", ()) or ():
        total += int(h.get("nfev", 0) or 0)
        out.append({"control_points": h.get("control_points"), "eof": h.get("eof"),
                    "nfev": h.get("nfev"), "cumulative_nfev": total,
                    "rms_radial": h.get("rms_radial"), "accepted": h.get("accepted")})
    return out


def preview(points: np.ndarray, req: dict[str, Any], report: Report,
            preview_points: int = 2000, library: Library | None = None) -> dict[str, Any]:
    """Job handler ``fit``: fit without storing (in ``library``'s time-limited children
    when given); the result has what the UI draws."""
    res = run_fit(points, req, report, library)
    report({"stage": "drawing", "levels": history_levels(res)})
    d = res.to_dict()
    params = params_dict(res, d)
    model = geometry.params_from_dict(params)
    return {
        "model": d["model"], "dim": d["dim"], "eof": d["eof"], "eof_name": d["eof_name"],
        "success": d["success"], "message": d["message"], "nfev": d["nfev"],
        "runtime_s": d["runtime_s"], "n_points": d["n_points"], "params": params,
        "metrics": d["metrics"], "signature_space": str(res.signature_space),
        "levels": history_levels(res),
        "points": np.round(geometry.subsample(points, preview_points), 6).tolist(),
        "geometry": geometry.geometry(model, 32),
        "splines": geometry.splines(model),
    }


def ingest(library: Library, points: np.ndarray, req: dict[str, Any],
           report: Report | None = None) -> dict[str, Any]:
    """Job handler ``ingest``: fit and store; returns the ids (nothing stored on error)."""
    if report is not None:
        report({"stage": "fitting", "model": req.get("model") or "superquadric",
                "n_points": int(len(points))})
    model = req.get("model")
    item = library.ingest_points(
        points, name=req["name"], label=req.get("label"), meta=req.get("meta") or {},
        models=[model] if model else None, seed=int(req.get("seed", 0)),
        options=req.get("options") or {}, source=req.get("filename"),
        info=req.get("info") or {}, space=req.get("space"))
    fit_ids = item["fit_ids"]
    return {"specimen_id": item["specimen_id"], "fit_id": fit_ids[0] if fit_ids else None,
            "fit_ids": fit_ids, "scan_id": item["scan_id"], "name": item["name"],
            "status": item["status"]}


def check_points_for_fit(points: np.ndarray, req: dict[str, Any]) -> None:
    """Cheap checks before queueing a job, so a hopeless upload fails now with a 4xx."""
    from shapelib.validate import check_points

    dim = points.shape[1] if points.ndim == 2 else 0
    model = req.get("model")
    if model == "superellipse" and dim != 2:
        raise InvalidParameterError(f"model 'superellipse' needs 2D points, got {dim}D")
    check_points(points)


__all__ = ["MAX_JSON_DEPTH", "MODELS", "check_option_budgets", "check_points_for_fit",
           "check_space", "fit_request", "history_levels", "ingest", "load_upload",
           "parse_control_points", "parse_json_object", "preview", "run_fit"]
