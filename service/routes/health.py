"""Liveness and readiness probes."""
from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse
from sqlalchemy.exc import SQLAlchemyError

from ..schemas import Health, Readiness
from .deps import RegistryDep

router = APIRouter(tags=["health"])


@router.get("/healthz", operation_id="health",
            summary="Liveness", response_model=Health)
def health() -> Health:
    """The process is up (it does not look at the database)."""
    return Health(status="ok")


@router.get("/readyz", operation_id="readiness",
            summary="Readiness", response_model=Readiness,
            responses={503: {"model": Readiness, "description": "The database cannot be reached."}})
def readiness(registry: RegistryDep):
    """The service can answer: the database is reachable. Also counts jobs by status."""
    try:
        counts = registry.queue.counts()
    except SQLAlchemyError as error:
        body = Readiness(status="unavailable", database=type(error).__name__, jobs={})
        return JSONResponse(body.model_dump(), status_code=503)
    return Readiness(status="ready", database="ok", jobs=counts)
