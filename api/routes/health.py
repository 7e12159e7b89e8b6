"""``GET /health`` and ``GET /spaces``."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter
from starlette.concurrency import run_in_threadpool

import shapelib

from ..deps import ReadAuth, ServicesDep
from ..schemas import ERRORS, Health, SpacesPublic

router = APIRouter(tags=["service"])


@router.get("/health", summary="Liveness and version", response_model=Health,
            response_model_exclude_unset=True)
def health() -> dict[str, Any]:
    """``{"status": "ok", "version": ...}`` (never needs a key)."""
    return {"status": "ok", "version": shapelib.__version__}


@router.get("/spaces", dependencies=ReadAuth, summary="Signature spaces with stored fits",
            response_model=SpacesPublic, response_model_exclude_unset=True, responses=ERRORS)
async def spaces(svc: ServicesDep) -> dict[str, Any]:
    """Each space's dimension, fit count and index type."""
    return {"spaces": await run_in_threadpool(svc.library.spaces)}
