"""A JSON response encoded with orjson, for the hot routes.

Same bytes as Starlette's :class:`~starlette.responses.JSONResponse` for the plain types these
routes return (compact separators, UTF-8, no ASCII escaping), about ten times faster for a page
of search results.  Non-finite floats become ``null`` instead of an encoding error (a 500).
"""

from __future__ import annotations

from typing import Any

import orjson
from starlette.responses import JSONResponse


class FastJSONResponse(JSONResponse):
    """:class:`~starlette.responses.JSONResponse` rendered by :func:`orjson.dumps`."""

    def render(self, content: Any) -> bytes:
        return orjson.dumps(content, option=orjson.OPT_SERIALIZE_NUMPY)


__all__ = ["FastJSONResponse"]
