"""Response schemas of the HTTP API (pydantic), one family per resource.

They document every JSON answer in the OpenAPI document (``/openapi.json``, ``/docs``,
``/redoc``).  Each model allows extra keys, so a field added to a service's answer is passed
through rather than dropped; nested records the core defines (fit parameters, metrics,
provenance) are typed as objects.  Routes that return a ready ``Response`` (the hot search
route, file downloads) skip validation; the others are checked against these models.
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field


class _Open(BaseModel):
    """A record that may carry more keys than it declares."""

    model_config = ConfigDict(extra="allow")


# -- service -------------------------------------------------------------------------------------
class Health(_Open):
    status: str = Field(examples=["ok"])
    version: str = Field(examples=["0.1.0"])


class SpaceInfo(_Open):
    space: str = Field(description="Signature space name", examples=["superquadric-3d-v1"])
    dim: int = Field(description="Signature length")
    version: int
    count: int = Field(description="Stored fits in the space")
    index_type: str = Field(description="auto, flat, hnsw or ivf")
    index_options: dict[str, Any] = {}


class SpacesPublic(_Open):
    spaces: list[SpaceInfo]


class ErrorBody(BaseModel):
    code: str | None = Field(description="Machine-readable kind, e.g. not_found")
    message: str = Field(description="One line naming the problem")
    status: int


class ErrorPublic(BaseModel):
    """Every 4xx/5xx answer."""

    error: ErrorBody


# -- specimens and fits ----------------------------------------------------------------------------
class FitSummary(_Open):
    fit_id: int
    specimen_id: int
    name: str = Field(description="Specimen name")
    label: str | None
    scan_id: int
    model: str = Field(examples=["superquadric"])
    signature_space: str
    status: str | None = None
    eof: float | None = Field(default=None, description="Error of fit (lower is closer)")
    runtime_s: float | None = None
    rerun_of: int | None = Field(default=None, description="Original fit of a rerun")
    created_at: str | None = None


class FitsPage(_Open):
    fits: list[FitSummary]
    limit: int
    next_after: int | None = Field(description="Pass as ``after`` for the next page")


class ScanPublic(_Open):
    id: int
    sha256: str
    n_points: int
    dim: int
    source_name: str | None
    source_format: str | None
    sampling: dict[str, Any] | None = None


class SpecimenRow(_Open):
    id: int
    name: str
    label: str | None
    meta: dict[str, Any] = {}
    created_at: str | None = None
    n_fits: int


class SpecimensPage(_Open):
    specimens: list[SpecimenRow]
    next_after: int | None = Field(description="Pass as ``after`` for the next page")
    limit: int
    next: str | None = Field(description="URL of the next page")


class SpecimenPublic(_Open):
    id: int
    name: str
    label: str | None
    meta: dict[str, Any] = {}
    created_at: str | None = None
    scans: list[ScanPublic]
    fits: list[FitSummary]


class FitPublic(FitSummary):
    """One fit with parameters, signature and provenance (config, versions, host, times)."""

    uid: str
    params: dict[str, Any] = Field(description="Model parameters (size, eps, rotation, ...)")
    signature: list[float] = Field(description="The canonical signature vector")
    signature_dim: int
    signature_version: int
    fit_kwargs: dict[str, Any] = {}
    versions: dict[str, Any] = {}
    reruns: list[int] = []


class Stored(_Open):
    """An upload stored (201) or found already stored (200)."""

    specimen_id: int
    fit_id: int | None
    fit_ids: list[int]
    scan_id: int
    name: str
    status: str = Field(description="stored or exists", examples=["stored"])


class JobAccepted(BaseModel):
    job_id: str
    status: str = Field(examples=["queued"])
    url: str = Field(description="Poll this for the job's status", examples=["/jobs/3f2a"])


class LabelChanged(_Open):
    specimen_id: int
    name: str
    label: str | None
    previous: str | None


class SpecimenDeleted(_Open):
    deleted: bool
    specimen_id: int
    name: str
    scans: int
    fits: int
    fit_ids: list[int]


class Rerun(_Open):
    fit_id: int
    new_fit_id: int
    match: bool = Field(description="Parameters and signature equal within the tolerances")
    max_param_diff: float | None
    max_signature_diff: float | None


class FitGeometry(_Open):
    fit_id: int
    model: str
    geometry: dict[str, Any] = Field(description="Mesh (3D) or polyline (2D) of the model")
    splines: list[dict[str, Any]] = Field(description="Exponent functions (extended fits)")
    points: list[list[float]] | None = None


# -- search ----------------------------------------------------------------------------------------
class SearchHit(_Open):
    rank: int = Field(description="1 = nearest")
    distance: float = Field(description="Euclidean distance between signatures in the space "
                                        "(0 = same shape; unitless, standardised components)")
    fit_id: int
    specimen_id: int
    name: str
    label: str | None
    scan_id: int | None = None
    model: str | None = None
    signature_space: str | None = None
    eof: float | None = None
    thumb_url: str | None = None


class SearchResults(_Open):
    space: str = Field(description="The signature space searched")
    query: dict[str, Any] = Field(description="The query: a fit id, or the uploaded file's fit")
    results: list[SearchHit]


# -- jobs, recovery, generation --------------------------------------------------------------------
class JobPublic(_Open):
    job_id: str
    kind: str = Field(description="fit (preview) or ingest")
    status: str = Field(description="queued, running, done or failed")
    progress: dict[str, Any] | None = None
    result: dict[str, Any] | None = None
    error: dict[str, Any] | None = Field(default=None, description="{code, message, status} "
                                         "of a failed job")


class OutlinePublic(_Open):
    n_points: int
    points: list[list[float]] = Field(description="Closed outline, world units, y up")


class GeneratedShape(_Open):
    dim: int
    params: dict[str, Any]
    geometry: dict[str, Any]
    splines: list[dict[str, Any]] = []


#: The error answers every route may give (documented once per route).
ERRORS: dict[int | str, dict[str, Any]] = {
    "4XX": {"model": ErrorPublic, "description": "Bad request; the message names the problem"},
}

__all__ = [
    "ERRORS",
    "ErrorPublic",
    "FitGeometry",
    "FitPublic",
    "FitSummary",
    "FitsPage",
    "GeneratedShape",
    "Health",
    "JobAccepted",
    "JobPublic",
    "LabelChanged",
    "OutlinePublic",
    "Rerun",
    "ScanPublic",
    "SearchHit",
    "SearchResults",
    "SpaceInfo",
    "SpacesPublic",
    "SpecimenDeleted",
    "SpecimenPublic",
    "SpecimenRow",
    "SpecimensPage",
    "Stored",
]
