"""The types of JSON values that are not validated yet (request bodies, error bodies, query parameters)."""
from __future__ import annotations

from typing import TypedDict

from typing_extensions import TypeAliasType

__all__ = ["JSON", "JSONObject", "ErrorEntry"]

JSON = TypeAliasType("JSON", "dict[str, JSON] | list[JSON] | str | int | float | bool | None")
"""Any JSON value."""
JSONObject = dict[str, JSON]
"""A JSON object."""


class ErrorEntry(TypedDict):
    """One error of a 422 (or 413) body: FastAPI's own shape."""

    loc: list[str | int]
    msg: str
    type: str
