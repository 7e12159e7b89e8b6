"""Drawing material for the API and the web UI: model geometry as JSON, mesh files, exponent
spline curves, SVG thumbnails and matplotlib plots.

Everything is computed by :mod:`shapelib` (the extended model and the plot module are used
when present; without them the matching requests get a 501 error, not a crash).
"""

from __future__ import annotations

import io
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from shapelib.errors import InvalidParameterError
from shapelib.params import SuperquadricParams

from .errors import NotAvailable

MESH_FORMATS = ("ply", "obj", "stl", "glb")
#: View of thumbnails: rotation about z, then tilt about x (radians).
_THUMB_VIEW = (-0.9, 1.0)
_PLOT_LOCK = threading.Lock()  # matplotlib's font cache and mathtext are not thread-safe


def extended_module() -> Any:
    """:mod:`shapelib.extended`, or a 501 error when the extended model is not installed."""
    try:
        from shapelib import extended
    except ImportError as exc:
        raise NotAvailable(f"the extended model is not available ({exc})") from None
    return extended


@dataclass(frozen=True)
class PartSet:
    """The parts of a multi-part fit (``model="parts"``), for drawing: each part's params."""

    parts: tuple[Any, ...]

    @property
    def dim(self) -> int:
        return dim_of(self.parts[0])

    def surface(self) -> Any:
        """The union of the parts (:class:`shapelib.segment.UnionSurface`), for plots."""
        from shapelib.segment import UnionSurface

        ext = extended_module()
        return UnionSurface([p if not isinstance(p, SuperquadricParams)
                             else ext.ExtendedParams.from_plain(p) for p in self.parts])


def params_from_dict(d: dict[str, Any]) -> Any:
    """Model parameters (plain, extended or a :class:`PartSet`) from a stored ``params``
    dict."""
    if "parts" in d:
        parts = d["parts"]
        if not isinstance(parts, list) or not parts:
            raise InvalidParameterError("a multi-part fit needs a non-empty list of parts")
        return PartSet(tuple(params_from_dict(p["params"]) for p in parts))
    if "controls_eta" in d or "controls" in d:
        return extended_module().ExtendedParams.from_dict(d)
    return SuperquadricParams.from_dict(d)


def params_of_fit(fit: dict[str, Any]) -> Any:
    """Model parameters of a fit record from :meth:`index.ShapeDB.get_fit`."""
    p = fit.get("params") or {}
    try:
        return params_from_dict(p)
    except (KeyError, TypeError, ValueError) as exc:
        raise InvalidParameterError(f"fit {fit.get('fit_id')} has parameters this server "
                                    f"cannot draw ({exc})") from None


def dim_of(params: Any) -> int:
    if isinstance(params, PartSet):
        return params.dim
    return int(np.asarray(params.size).size)


def mesh_of(params: Any, resolution: int) -> Any:
    """``trimesh.Trimesh`` of a 3D model (the parts of a :class:`PartSet` concatenated)."""
    if isinstance(params, PartSet):
        import trimesh

        return trimesh.util.concatenate([mesh_of(p, resolution) for p in params.parts])
    if isinstance(params, SuperquadricParams):
        from shapelib import superquadric

        return superquadric.mesh(params, resolution)
    return params.mesh(resolution)


def polyline_of(params: Any, n: int) -> np.ndarray:
    """Closed polyline (n, 2) of a 2D model."""
    if isinstance(params, SuperquadricParams):
        from shapelib import superquadric

        return superquadric.polyline(params, n)
    return params.polyline(n)


def geometry(params: Any, resolution: int = 32) -> dict[str, Any]:
    """JSON-ready geometry: 3D ``vertices`` (n, 3) and ``faces`` (m, 3); 2D ``polyline``.

    A :class:`PartSet` gives ``{"dim", "parts": [geometry of each part]}``, which the web
    page draws in distinct colours.
    """
    if isinstance(params, PartSet):
        return {"dim": params.dim, "parts": [geometry(p, resolution) for p in params.parts]}
    if dim_of(params) == 3:
        m = mesh_of(params, resolution)
        return {"dim": 3, "vertices": np.round(np.asarray(m.vertices), 6).tolist(),
                "faces": np.asarray(m.faces).tolist()}
    line = polyline_of(params, 8 * resolution)
    return {"dim": 2, "polyline": np.round(line, 6).tolist()}


def splines(params: Any, samples: int = 121) -> list[dict[str, Any]]:
    """Exponent functions: ``name``, angles ``t``, ``values``, control ``knots``/``controls``.

    A plain model gives constant curves (its exponents); a :class:`PartSet` the curves of
    every part, named ``part k: ...``.
    """
    if isinstance(params, PartSet):
        return [{**c, "name": f"part {k + 1}: {c['name']}"}
                for k, p in enumerate(params.parts) for c in splines(p, samples)]
    if isinstance(params, SuperquadricParams):
        eps = params.eps
        if params.dim == 3:
            items = [("f(eta) latitude", -np.pi / 2, np.pi / 2, [eps[0]]),
                     ("g(omega) longitude", -np.pi, np.pi, [eps[1]])]
        else:
            items = [("f(theta)", -np.pi, np.pi, [eps[0]])]
        out = []
        for name, lo, hi, c in items:
            t = np.linspace(lo, hi, samples)
            out.append({"name": name, "t": t.tolist(), "values": [float(c[0])] * samples,
                        "knots": [float(0.5 * (lo + hi))], "controls": [float(c[0])]})
        return out
    from shapelib.spline import latitude_spline, longitude_spline

    if params.dim == 3:
        specs = [("f(eta) latitude", latitude_spline(len(params.controls_eta)),
                  params.controls_eta, params.eps_eta, -np.pi / 2, np.pi / 2),
                 ("g(omega) longitude", longitude_spline(len(params.controls_omega)),
                  params.controls_omega, params.eps_omega, -np.pi, np.pi)]
    else:
        specs = [("f(theta)", longitude_spline(len(params.controls)), params.controls,
                  params.eps_theta, -np.pi, np.pi)]
    out = []
    for name, sp, c, fun, lo, hi in specs:
        t = np.linspace(lo, hi, samples)
        out.append({"name": name, "t": t.tolist(), "values": np.asarray(fun(t)).tolist(),
                    "knots": np.asarray(sp.knots).tolist(), "controls": np.asarray(c).tolist()})
    return out


def mesh_file(params: Any, fmt: str, resolution: int = 64) -> tuple[bytes, str]:
    """The model as a mesh file; returns ``(content, media type)``.

    2D models are extruded to a thin prism (height 5% of the outline's extent) so every format
    still opens in mesh viewers.
    """
    fmt = fmt.lower()
    if fmt not in MESH_FORMATS:
        raise InvalidParameterError(f"format must be one of {', '.join(MESH_FORMATS)}, got "
                                    f"{fmt!r}")
    if dim_of(params) == 3:
        m = mesh_of(params, resolution)
    elif isinstance(params, PartSet):
        import trimesh

        lines = [polyline_of(p, 8 * resolution) for p in params.parts]
        height = 0.05 * float(np.ptp(np.vstack(lines), axis=0).max())
        m = trimesh.util.concatenate([_prism(line, height) for line in lines])
    else:
        line = polyline_of(params, 8 * resolution)
        m = _prism(line, 0.05 * float(np.ptp(line, axis=0).max()))
    data = m.export(file_type=fmt)
    if isinstance(data, str):
        data = data.encode()
    media = {"ply": "application/octet-stream", "obj": "text/plain", "stl": "model/stl",
             "glb": "model/gltf-binary"}[fmt]
    return bytes(data), media


def _prism(line: np.ndarray, height: float) -> Any:
    """A closed prism over a star-shaped closed polyline (n, 2), fan-triangulated caps."""
    import trimesh

    n = len(line)
    c = line.mean(axis=0)
    bottom = np.column_stack([line, np.zeros(n)])
    top = np.column_stack([line, np.full(n, height)])
    verts = np.vstack([bottom, top, [[c[0], c[1], 0.0]], [[c[0], c[1], height]]])
    i = np.arange(n)
    j = (i + 1) % n
    cb, ct = 2 * n, 2 * n + 1
    faces = np.vstack([np.column_stack([i, j, n + j]), np.column_stack([i, n + j, n + i]),
                       np.column_stack([np.full(n, cb), j, i]),
                       np.column_stack([np.full(n, ct), n + i, n + j])])
    m = trimesh.Trimesh(vertices=verts, faces=faces, process=False)
    if m.volume < 0:
        m.invert()
    return m


def _project(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Screen coordinates (n, 2) and depth (n,) of world points under the thumbnail view."""
    a, b = _THUMB_VIEW
    rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    rx = np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]])
    w = (v - v.mean(axis=0)) @ (rx @ rz).T
    return w[:, :2], w[:, 2]


def thumbnail_svg(params: Any, size: int = 96, resolution: int = 12) -> str:
    """A small flat-shaded SVG drawing of the model (painter's algorithm, no WebGL).

    Drawn in the model's own frame (identity pose), so similar shapes look alike whatever
    their pose in the scan.
    """
    d = dim_of(params)
    if not isinstance(params, PartSet):  # a part set keeps its parts' relative poses
        params = params.replace(rotation=np.eye(d), translation=np.zeros(d))
    if d == 3:
        m = mesh_of(params, resolution)
        v = np.asarray(m.vertices, float)
        f = np.asarray(m.faces)
        xy, depth = _project(v)
        xy[:, 1] = -xy[:, 1]
        tri = v[f]
        nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True) + 1e-300
        a, b = _THUMB_VIEW
        rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        rx = np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]])
        view_n = nrm @ (rx @ rz).T
        facing = view_n[:, 2] > 0
        light = np.clip(view_n @ np.array([-0.3, 0.4, 0.87]), 0, 1)
        order = np.argsort(depth[f].mean(axis=1))
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        scale = 0.9 * size / max(float((hi - lo).max()), 1e-12)
        pix = (xy - (lo + hi) / 2) * scale + size / 2
        polys = []
        for i in order:
            if not facing[i]:
                continue
            g = int(60 + 170 * light[i])
            pts = " ".join(f"{x:.1f},{y:.1f}" for x, y in pix[f[i]])
            polys.append(f'<polygon points="{pts}" fill="rgb({g // 3},{g // 2 + 40},{g})" '
                         f'stroke="rgb({g // 3},{g // 2 + 40},{g})" stroke-width="0.3"/>')
        body = "".join(polys)
    else:
        lines = [polyline_of(p, 128) for p in
                 (params.parts if isinstance(params, PartSet) else [params])]
        allp = np.vstack(lines)
        lo, hi = allp.min(axis=0), allp.max(axis=0)
        scale = 0.9 * size / max(float((hi - lo).max()), 1e-12)
        body = ""
        for line in lines:
            pix = (line - (lo + hi) / 2) * scale + size / 2
            pix[:, 1] = size - pix[:, 1]
            pts = " ".join(f"{x:.1f},{y:.1f}" for x, y in pix)
            body += (f'<polygon points="{pts}" fill="#9cc3e6" stroke="#1f5f99" '
                     'stroke-width="1.5"/>')
    return (f'<svg xmlns="http://www.w3.org/2000/svg" width="{size}" height="{size}" '
            f'viewBox="0 0 {size} {size}">{body}</svg>')


def plot_png(params: Any, points: np.ndarray | None, kind: str = "fit",
             history: Sequence[dict[str, Any]] | None = None, title: str | None = None) -> bytes:
    """A matplotlib figure as PNG: ``fit`` (model over data), ``controls`` (exponent splines)
    or ``history`` (EOF per level)."""
    try:
        from shapelib import plot
    except ImportError as exc:
        raise NotAvailable(f"plotting is not available ({exc})") from None
    with _PLOT_LOCK:
        if kind == "fit":
            model = params.surface() if isinstance(params, PartSet) else params
            fig = plot.plot_fit(model, points, views=1 if dim_of(params) == 3 else 3,
                                max_points=2000, title=title)
        elif kind == "controls":
            if isinstance(params, PartSet):
                raise InvalidParameterError("kind=controls draws one model's exponent "
                                            "splines; this is a multi-part fit")
            fig = plot.plot_controls(params)
        elif kind == "history":
            fig = plot.plot_history({"history": list(history or [])})
        else:
            raise InvalidParameterError(f"kind must be fit, controls or history, got {kind!r}")
        buf = io.BytesIO()
        fig.savefig(buf, format="png", bbox_inches="tight", dpi=80)
    return buf.getvalue()


def subsample(points: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """At most ``n`` of ``points`` (a seeded choice, order kept)."""
    if len(points) <= n:
        return points
    idx = np.sort(np.random.default_rng(seed).choice(len(points), n, replace=False))
    return points[idx]


def build_params(*, size: Sequence[float], eps: Sequence[float] | None = None,
                 controls_eta: Sequence[float] | None = None,
                 controls_omega: Sequence[float] | None = None,
                 controls: Sequence[float] | None = None) -> Any:
    """Identity-pose parameters from slider values (extended when control lists are given)."""
    dim = len(size)
    if dim not in (2, 3):
        raise InvalidParameterError(f"size must have 2 or 3 values, got {dim}")
    if controls_eta or controls_omega or controls:
        ext = extended_module()
        if dim == 3:
            if not (controls_eta and controls_omega):
                raise InvalidParameterError("a 3D extended shape needs controls_eta and "
                                            "controls_omega")
            return ext.ExtendedParams(size=size, controls_eta=controls_eta,
                                      controls_omega=controls_omega)
        if not controls:
            raise InvalidParameterError("a 2D extended shape needs controls")
        return ext.ExtendedParams(size=size, controls=controls)
    if eps is None:
        eps = [1.0] * (2 if dim == 3 else 1)
    return SuperquadricParams(size=size, eps=eps)


def sample(params: Any, n: int, *, noise: float = 0.0, seed: int = 0) -> np.ndarray:
    """``n`` surface points of a model with Gaussian noise (fraction of the largest axis)."""
    if isinstance(params, SuperquadricParams):
        from shapelib import superquadric

        pts = superquadric.sample_surface(params, n, seed=seed)
    else:
        pts = params.sample_surface(n, seed=seed)
    if noise > 0:
        rng = np.random.default_rng(seed + 1)
        pts = pts + rng.normal(0.0, noise * float(np.max(params.size)), pts.shape)
    return pts


__all__ = ["MESH_FORMATS", "PartSet", "build_params", "geometry", "mesh_file", "params_from_dict",
           "params_of_fit", "plot_png", "sample", "splines", "subsample", "thumbnail_svg"]
