"""``GET /generate``: the geometry of a shape from slider values, for the generator UI."""

from __future__ import annotations

from typing import Annotated, Any

import numpy as np
from fastapi import APIRouter, Query
from starlette.concurrency import run_in_threadpool

from .. import geometry
from ..deps import MAX_INT
from ..errors import Invalid
from ..schemas import ERRORS, GeneratedShape

router = APIRouter(tags=["generate"])

MAX_CONTROLS = 16


def _floats(text: str | None, what: str, *, lo: float, hi: float) -> list[float] | None:
    if text is None or not text.strip():
        return None
    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise Invalid(f"{what} must be comma-separated numbers, got {text!r}") from None
    if not vals or len(vals) > MAX_CONTROLS:
        raise Invalid(f"{what} needs 1 to {MAX_CONTROLS} values, got {len(vals)}")
    bad = [v for v in vals if not (np.isfinite(v) and lo <= v <= hi)]
    if bad:
        raise Invalid(f"{what} values must be in [{lo:g}, {hi:g}], got {bad[0]:g}")
    return vals


@router.get("/generate", summary="Mesh (3D) or outline (2D) of a shape from parameters",
            response_model=GeneratedShape, response_model_exclude_unset=True, responses=ERRORS)
async def generate(
    size: Annotated[str, Query(description="Semi-axes, 2 or 3 comma-separated values")]
    = "1,0.7,0.5",
    eps: Annotated[str | None, Query(description="Plain model exponents (3D: e1,e2; 2D: e)")]
    = None,
    controls_eta: Annotated[str | None, Query(description="Extended 3D: latitude controls")]
    = None,
    controls_omega: Annotated[str | None, Query(description="Extended 3D: longitude controls")]
    = None,
    controls: Annotated[str | None, Query(description="Extended 2D: controls")] = None,
    resolution: Annotated[int, Query(ge=4, le=96)] = 24,
    points: Annotated[int, Query(ge=0, le=20000, description="Also sample this many surface "
                                                            "points")] = 0,
    noise: Annotated[float, Query(ge=0, le=0.5)] = 0.0,
    seed: Annotated[int, Query(ge=0, le=MAX_INT)] = 0,
) -> dict[str, Any]:
    """``{"dim", "geometry": {vertices, faces} | {polyline}, "splines", "params"[, "points"]}``.
    Open to everyone (computes, stores nothing)."""
    sz = _floats(size, "size", lo=1e-3, hi=1e3)
    if sz is None or len(sz) not in (2, 3):
        raise Invalid(f"size must have 2 or 3 values, got {size!r}")

    def work() -> dict[str, Any]:
        params = geometry.build_params(
            size=sz, eps=_floats(eps, "eps", lo=0.05, hi=4.0),
            controls_eta=_floats(controls_eta, "controls_eta", lo=0.05, hi=4.0),
            controls_omega=_floats(controls_omega, "controls_omega", lo=0.05, hi=4.0),
            controls=_floats(controls, "controls", lo=0.05, hi=4.0))
        out: dict[str, Any] = {"dim": len(sz), "params": params.to_dict(),
                               "geometry": geometry.geometry(params, resolution),
                               "splines": geometry.splines(params, 61)}
        if points:
            pts = geometry.sample(params, points, noise=noise, seed=seed)
            out["points"] = np.round(pts, 6).tolist()
        return out

    return await run_in_threadpool(work)
