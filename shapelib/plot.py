"""Figures of fits: data against model, exponent splines, EOF per level.

matplotlib is imported on first use and only its object API with the Agg canvas is used (no
``pyplot`` global state), so figures render headless and in threads.  Every function returns the
:class:`matplotlib.figure.Figure` and, given ``path``, writes it (PNG, or any format matplotlib
infers from the extension).
"""

from __future__ import annotations

import json
import os
from typing import Any

import numpy as np

from .errors import InvalidParameterError

_VIEWS = ((20.0, -60.0), (90.0, -90.0), (0.0, -90.0), (0.0, 0.0))


def _figure(w: float, h: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: str | os.PathLike[str] | None):
    if path is not None:
        fig.savefig(os.fspath(path), bbox_inches="tight")
    return fig


def _model_of(obj: Any) -> Any:
    """Something with ``sample_surface`` / ``mesh`` (a result, params, or a union)."""
    from .params import SuperquadricParams

    if isinstance(obj, SuperquadricParams):
        from .extended import ExtendedParams

        return ExtendedParams.from_plain(obj)
    return obj


def _dim(model: Any) -> int:
    return int(model.sample_surface(1).shape[1])


def plot_fit(result: Any, points: Any = None, path: str | os.PathLike[str] | None = None, *,
             views: int = 3, max_points: int = 4000, title: str | None = None):
    """Data points against the fitted model.

    Parameters
    ----------
    result : FitResult, ExtendedFitResult, SegmentResult, SliceResult or params
    points : (N, d) array_like, optional
        The data (drawn as dots).
    path : path, optional
        Where to write the figure.
    views : int in 1..4
        3D: panels with different view directions (perspective, top, front, side).
    max_points : int
        Data points drawn at most (a seeded subsample).
    """
    model = _model_of(result)
    dim = _dim(model)
    pts = None if points is None else np.asarray(points, dtype=float)
    if pts is not None and (pts.ndim != 2 or pts.shape[1] != dim):
        raise InvalidParameterError(f"points must be (N, {dim}) to plot against a {dim}D model, "
                                    f"got {pts.shape}")
    if pts is not None and len(pts) > max_points:
        pts = pts[np.random.default_rng(0).choice(len(pts), max_points, replace=False)]
    if dim == 2:
        fig = _figure(5, 5)
        ax = fig.add_subplot()
        lines = model.mesh(64)
        for line in lines if isinstance(lines, list) else [lines]:
            closed = np.vstack([line, line[:1]])
            ax.plot(closed[:, 0], closed[:, 1], "-", color="C1", lw=1.5, label="model")
        if pts is not None:
            ax.plot(pts[:, 0], pts[:, 1], ".", color="C0", ms=3, label="data")
        ax.set_aspect("equal")
        ax.legend(loc="best", fontsize=8)
    else:
        if not 1 <= int(views) <= len(_VIEWS):
            raise InvalidParameterError(f"views must be in 1..{len(_VIEWS)}, got {views}")
        fig = _figure(4.2 * int(views), 4.4)
        mesh = model.mesh(32)
        v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
        lo = v.min(axis=0) if pts is None else np.minimum(v.min(axis=0), pts.min(axis=0))
        hi = v.max(axis=0) if pts is None else np.maximum(v.max(axis=0), pts.max(axis=0))
        mid, half = (lo + hi) / 2, (hi - lo).max() / 2
        for k in range(int(views)):
            ax = fig.add_subplot(1, int(views), k + 1, projection="3d")
            ax.plot_trisurf(v[:, 0], v[:, 1], v[:, 2], triangles=f, color="C1", alpha=0.35,
                            linewidth=0.0)
            if pts is not None:
                ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], s=1, color="C0")
            ax.view_init(elev=_VIEWS[k][0], azim=_VIEWS[k][1])
            for setter, m in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), mid, strict=True):
                setter(m - half, m + half)
            ax.set_box_aspect((1, 1, 1))
            ax.set_xlabel("x")
            ax.set_ylabel("y")
            ax.set_zlabel("z")
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def plot_controls(params: Any, path: str | os.PathLike[str] | None = None):
    """Control points of each exponent function with the spline through them.

    Parameters
    ----------
    params : ExtendedParams, an extended result, or SuperquadricParams (constants)
    """
    from .extended import ExtendedParams
    from .spline import latitude_spline, longitude_spline

    p = getattr(params, "params", params)
    if not isinstance(p, ExtendedParams):
        p = ExtendedParams.from_plain(p)
    if p.dim == 3:
        panels = [("f(eta), latitude", latitude_spline(len(p.controls_eta)), p.controls_eta,
                   p.eps_eta, (-np.pi / 2, np.pi / 2)),
                  ("g(omega), longitude", longitude_spline(len(p.controls_omega)),
                   p.controls_omega, p.eps_omega, (-np.pi, np.pi))]
    else:
        panels = [("f(theta)", longitude_spline(len(p.controls)), p.controls, p.eps_theta,
                   (-np.pi, np.pi))]
    fig = _figure(5 * len(panels), 3.6)
    for k, (name, sp, c, fun, (lo, hi)) in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), k + 1)
        t = np.linspace(lo, hi, 400)
        ax.plot(t, fun(t), "-", color="C1", label="spline")
        knots, vals = sp.knots, c
        if sp.periodic:  # show the closing knot too
            knots, vals = np.append(knots, hi), np.append(c, c[0])
        ax.plot(knots, vals, "o", color="C0", label=f"{len(c)} control points")
        ax.set_xlabel("angle (rad)")
        ax.set_ylabel("exponent")
        ax.set_title(name)
        ax.set_xlim(lo, hi)
        ax.legend(loc="best", fontsize=8)
    return _save(fig, path)


def plot_history(result: Any, path: str | os.PathLike[str] | None = None):
    """EOF against level (control points) and against cumulative evaluations (iterations)."""
    hist = list(getattr(result, "history", ()) or (result.get("history", ())
                                                   if isinstance(result, dict) else ()))
    if not hist:
        raise InvalidParameterError("the result has no history to plot (fit with "
                                    "model='extended')")
    p = np.array([h["control_points"] for h in hist])
    eof = np.array([h["eof"] for h in hist])
    nfev = np.cumsum([h.get("nfev", 0) for h in hist])
    fig = _figure(10, 3.6)
    ax = fig.add_subplot(1, 2, 1)
    ax.semilogy(p, eof, "o-", color="C0")
    ax.set_xlabel("control points per exponent (level)")
    ax.set_ylabel("EOF")
    ax2 = fig.add_subplot(1, 2, 2)
    ax2.semilogy(nfev, eof, "s-", color="C2")
    for pi, ni, ei in zip(p, nfev, eof, strict=True):
        ax2.annotate(str(pi), (ni, ei), textcoords="offset points", xytext=(3, 3), fontsize=7)
    ax2.set_xlabel("cumulative evaluations")
    ax2.set_ylabel("EOF")
    return _save(fig, path)


def render(source: Any, out: str | os.PathLike[str], *, points: Any = None,
           model: str = "superquadric", **fit_options: Any):
    """Plot a result JSON or a point file to ``out`` (what ``shapelib plot`` calls).

    Parameters
    ----------
    source : path or dict
        A result saved with ``to_dict()`` (``.json``): the model is drawn, with ``points`` when
        given.  Any other file is loaded with :func:`shapelib.load_points` and fitted with
        :func:`shapelib.fit` (``model``, ``**fit_options``), then drawn with its points.
    out : path
        Output image.
    points : path or (N, d) array, optional
        Data to overlay on a JSON result.
    """
    from .fit_extended import result_from_dict
    from .io import load_points

    if isinstance(source, dict) or str(source).lower().endswith(".json"):
        if isinstance(source, dict):
            d = source
        else:
            with open(source, encoding="utf-8") as fh:
                d = json.load(fh)
        if d.get("model") in ("segmented", "sliced"):
            raise InvalidParameterError(f"plotting a saved {d['model']} result is not "
                                        "supported; plot the result object")
        model_obj = result_from_dict(d)
        pts = None
        if points is not None:
            pts = load_points(points) if isinstance(points, str | os.PathLike) else points
        return plot_fit(model_obj, pts, out)
    from .fit import fit

    pts = load_points(source)
    res = fit(pts, model=model, **fit_options)
    return plot_fit(res, pts, out, title=f"{res.model}: {res.eof_name} = {res.eof:.4g}")


__all__ = ["plot_controls", "plot_fit", "plot_history", "render"]
