"""The rules for specimen names, labels and metadata, whatever their source (form field,
file name, CLI option).

A name or label is stored as given after stripping surrounding whitespace, and refused
(:class:`~index.errors.BadRequest`, naming the problem) when it is empty, longer than
:data:`NAME_MAX` characters, or holds a control, format (bidirectional overrides such as
U+202E, zero-width characters), surrogate or line/paragraph-separator character: those
make a listing show something else than what is stored.  Metadata must be JSON with finite
numbers (a stored NaN would come back as null).
"""

from __future__ import annotations

import math
import unicodedata
from typing import Any

from .errors import BadRequest

#: Longest name or label, in characters (the database columns hold 255).
NAME_MAX = 255
_REFUSED = {"Cc": "control", "Cf": "format/bidirectional", "Cs": "surrogate",
            "Zl": "line separator", "Zp": "paragraph separator"}


def check_name(value: str, what: str = "name") -> str:
    """``value`` stripped, or :class:`BadRequest` saying why it cannot be stored."""
    if not isinstance(value, str):
        raise BadRequest(f"{what} must be a string, got {type(value).__name__}")
    s = value.strip()
    if not s:
        raise BadRequest(f"{what} must be a non-empty string")
    if len(s) > NAME_MAX:
        raise BadRequest(f"{what} is {len(s):,} characters long, more than the limit of "
                         f"{NAME_MAX}")
    for i, ch in enumerate(s):
        kind = _REFUSED.get(unicodedata.category(ch))
        if kind is not None:
            raise BadRequest(f"{what} holds a {kind} character (U+{ord(ch):04X}) at "
                             f"position {i}")
    return s


def check_label(value: str | None) -> str | None:
    """:func:`check_name` for a label (``None`` stays ``None``)."""
    return None if value is None else check_name(value, "label")


def check_meta(meta: dict[str, Any] | None) -> dict[str, Any]:
    """``meta`` (``None`` -> ``{}``), or :class:`BadRequest` for a non-finite number in it."""
    if meta is None:
        return {}
    if not isinstance(meta, dict):
        raise BadRequest(f"meta must be a mapping, got {type(meta).__name__}")
    stack: list[tuple[str, Any]] = [("meta", meta)]
    while stack:
        where, v = stack.pop()
        if isinstance(v, float) and not math.isfinite(v):
            raise BadRequest(f"{where} is {v}; metadata numbers must be finite")
        if isinstance(v, dict):
            stack.extend((f"{where}.{k}", x) for k, x in v.items())
        elif isinstance(v, list | tuple):
            stack.extend((f"{where}[{i}]", x) for i, x in enumerate(v))
    return meta


__all__ = ["NAME_MAX", "check_label", "check_meta", "check_name"]
