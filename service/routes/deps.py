"""Dependencies and documented error answers shared by the routes."""
from __future__ import annotations

from typing import Annotated, Any

from fastapi import Depends, Path, Request

from ..registry import Registry
from ..schemas import InvalidBody, Message, NotReadyBody
from ..settings import Settings


def _registry(request: Request) -> Registry:
    return request.app.state.registry


def _settings(request: Request) -> Settings:
    return request.app.state.settings


RegistryDep = Annotated[Registry, Depends(_registry)]
Ref = Annotated[str, Path(description="A manipulator id, or its name.", max_length=200,
                          examples=["wenger-chablat"])]
SettingsDep = Annotated[Settings, Depends(_settings)]

_ERRORS: dict[int, dict[str, Any]] = {
    404: {"model": Message, "description": "No manipulator has this id or name."},
    409: {"model": NotReadyBody, "description": "The analysis is not ready: its status is in the body."},
    413: {"model": InvalidBody, "description": "More items (poses, joint vectors, designs) than the server accepts."},
    422: {"model": InvalidBody, "description": "Invalid input: each error names its field in `loc`."},
    503: {"model": Message, "description": "The database is locked by another process past the lock "
                                           "timeout, or unreachable: retry after `Retry-After` seconds.",
          "headers": {"Retry-After": {"description": "Seconds to wait before retrying.",
                                      "schema": {"type": "integer"}}}},
}


def error_responses(*codes: int) -> dict[int, dict[str, Any]]:
    """OpenAPI ``responses`` for these error statuses, so every answer a
    route can give is documented (and checked by the schema tests)."""
    return {code: _ERRORS[code] for code in codes}
