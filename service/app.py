"""The FastAPI application (``create_app``)."""
from __future__ import annotations

import gc
import logging
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import HTMLResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from sqlalchemy.exc import OperationalError
from sqlalchemy.exc import TimeoutError as PoolTimeout
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from kinematics import InputError
from octree_store.analysis import ALGORITHM_VERSION

from .errors import BodyTooLarge, DatabaseUnavailable, ServiceError, as_service_error, validation_errors
from .jobs import EmbeddedWorker, LeaseJanitor
from .observability import Metrics, RequestContext
from .registry import Registry
from .routes import designs, explorer, figures, health, kinematics, manipulators, meshes
from .routes.deps import QueryToken, QueueToken
from .settings import Settings

__all__ = ["create_app"]

log = logging.getLogger(__name__)

STATIC_DIR = Path(__file__).parent / "static"
STATIC_URL = "/static"
OPENAPI_URL = "/openapi.json"

_TAGS = [
    {"name": "kinematics", "description": "Stateless inverse and forward kinematics of any geometry."},
    {"name": "manipulators", "description": "Analyses (workspace, aspects, uniqueness domains), built "
                                            "by workers and cached by content hash, and queries on them."},
    {"name": "designs", "description": "Comparing designs: a list of geometries or a parameter sweep, "
                                       "one analysis per design, and a table of their figures of merit."},
    {"name": "figures", "description": "PNG figures of an analysis: workspace, singular surface, aspects, "
                                       "basic regions, uniqueness domains, joint space, paths."},
    {"name": "meshes", "description": "Triangle meshes (PLY, STL, GLB) of the workspace, aspects, singular surface, "
                                      "basic regions and uniqueness domains, for CAD and viewers."},
    {"name": "health", "description": "Probes for orchestrators."},
]


def create_app(settings: Settings | None = None) -> FastAPI:
    """The API, bound to the database of ``settings`` (from the environment by default).

    Building the app connects to the database, creates missing tables and
    registers ``wenger-chablat`` at the default depth, so the app is usable
    by any ASGI transport, with or without lifespan events.  With
    ``settings.embedded_worker`` the lifespan also runs a worker process.
    """
    settings = settings or Settings()
    registry = Registry(settings)
    registry.manipulators.register_seed()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        janitor = LeaseJanitor(registry.queue, settings.heartbeat_seconds).start()
        worker = EmbeddedWorker(settings).start() if settings.embedded_worker else None
        app.state.embedded_worker = worker
        # Everything alive now (the modules, the app, its models' schemas: some 150 000 objects) lives
        # as long as the process: out of the collector's generations, a full collection no longer
        # walks them.  Under load those collections ran every few dozen plan requests (each answer's
        # thousands of path tuples promoted while 50 requests are in flight), at about 1 ms of CPU
        # per request (docs/performance.md, "Plan requests' own cost").  Given back at shutdown, so
        # that a process running many apps (the tests) does not keep their garbage for good.
        gc.freeze()
        try:
            yield
        finally:
            gc.unfreeze()
            if worker is not None:
                worker.stop()
            janitor.stop()
            registry.close()

    app = FastAPI(
        title="assembly-modes",
        version=f"1 (algorithm {ALGORITHM_VERSION})",
        summary="Assembly modes and uniqueness domains of planar fully-parallel manipulators: the 3-RPR, the "
                "3-PRR and the 3-RRR.",
        openapi_tags=_TAGS,
        openapi_url=OPENAPI_URL,
        docs_url=None,  # served below with local assets
        redoc_url=None,
        lifespan=lifespan,
    )
    app.state.settings = settings
    app.state.registry = registry
    app.state.embedded_worker = None

    # Every error is mapped here, once: a route raises (or lets through) the
    # service's errors and the library's InputErrors, and catches neither.
    @app.exception_handler(ServiceError)
    @app.exception_handler(InputError)
    async def _service_error(_request: Request, error: ServiceError | InputError):
        error = as_service_error(error)
        return JSONResponse(error.body(), status_code=error.status_code, headers=error.headers())

    @app.exception_handler(OperationalError)
    @app.exception_handler(PoolTimeout)
    async def _database_unavailable(request: Request, error: Exception):
        # A lock held elsewhere past the lock timeout, or the database gone:
        # the client should come back, not see a 500.
        log.warning("%s %s: database unavailable: %s", request.method, request.url.path, error)
        return await _service_error(request, DatabaseUnavailable(error))

    @app.exception_handler(RequestValidationError)
    async def _invalid(request: Request, error: RequestValidationError):
        errors = validation_errors(error.errors())
        content_type = request.headers.get("content-type", "")
        if any(e["loc"][:1] == ["body"] for e in errors) and not _is_json(content_type):
            # FastAPI reads any other content type as raw bytes and then says
            # "Input should be a valid dictionary", which hides the cause.
            errors = [{"loc": ["body"], "type": "content_type",
                       "msg": f"the request body must be JSON sent with Content-Type: application/json, "
                              f"not {content_type or 'no Content-Type'}"}]
        return JSONResponse({"detail": errors}, status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, error: StarletteHTTPException):
        # FastAPI answers 400 only for a body it cannot decode (not UTF-8, a
        # broken multipart): invalid input, hence 422 like every other.
        if error.status_code == 400:
            return JSONResponse({"detail": [{"loc": ["body"], "msg": str(error.detail), "type": "body_decode"}]},
                                status_code=422)
        if error.status_code == 413:
            return await _service_error(request, BodyTooLarge(settings.max_body_bytes))
        return await http_exception_handler(request, error)

    app.add_middleware(BodySizeLimit, max_bytes=settings.max_body_bytes)
    if settings.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=settings.cors_origins,
                           allow_methods=["GET", "POST", "DELETE"], allow_headers=["*"],
                           expose_headers=["X-Request-ID", "Link"])
    metrics = Metrics(registry.queue.counts, registry.queue.build_seconds, lambda: len(registry.analyses.cache))
    # Outermost: every answer, a refused body's included, has its id and is counted.
    app.add_middleware(RequestContext, metrics=metrics)
    app.state.metrics = metrics

    app.include_router(kinematics.router, dependencies=[QueryToken])
    app.include_router(manipulators.router, dependencies=[QueryToken])
    # Comparing designs queues their builds: the token guards it like a registration.
    app.include_router(designs.router, dependencies=[QueueToken])
    app.include_router(figures.router, dependencies=[QueryToken])
    app.include_router(meshes.router, dependencies=[QueryToken])
    # The page is static; its own requests to the API carry no token.
    app.include_router(explorer.router)
    app.include_router(health.router)
    _add_docs(app)
    return app


def _is_json(content_type: str) -> bool:
    media_type = content_type.split(";", 1)[0].strip().lower()
    return media_type == "application/json" or (media_type.startswith("application/") and media_type.endswith("+json"))


class BodySizeLimit:
    """ASGI middleware: refuse a request body over ``max_bytes`` with 413.

    A declared ``Content-Length`` over the limit is answered before anything
    is read; a chunked body is counted as it arrives and refused once it is
    over.  Either way an over-large body is never held in memory or parsed.
    """

    def __init__(self, app: ASGIApp, max_bytes: int):
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = dict(scope["headers"]).get(b"content-length", b"")
        if declared.isdigit() and int(declared) > self.max_bytes:
            error = BodyTooLarge(self.max_bytes)
            await JSONResponse(error.body(), status_code=error.status_code)(scope, receive, send)
            return
        received = 0

        async def counted() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self.max_bytes:
                    # FastAPI passes an HTTPException raised while it reads
                    # the body on to the app's handler (below: a JSON 413).
                    raise StarletteHTTPException(413)
            return message

        await self.app(scope, counted, send)


def _add_docs(app: FastAPI) -> None:
    """Swagger UI at /docs and ReDoc at /redoc, from ``service/static`` only.

    Nothing is fetched from another host: the pages work offline and leak
    no visit to a CDN (see ``static/VERSIONS``).
    """
    app.mount(STATIC_URL, StaticFiles(directory=STATIC_DIR), name="static")

    @app.get("/docs", include_in_schema=False)
    async def swagger_ui() -> HTMLResponse:
        return get_swagger_ui_html(
            openapi_url=OPENAPI_URL, title=f"{app.title} - Swagger UI",
            swagger_js_url=f"{STATIC_URL}/swagger-ui/swagger-ui-bundle.js",
            swagger_css_url=f"{STATIC_URL}/swagger-ui/swagger-ui.css",
            swagger_favicon_url=f"{STATIC_URL}/swagger-ui/favicon-32x32.png",
            # The default shows a badge loaded from the online validator.
            swagger_ui_parameters={"validatorUrl": None})

    @app.get("/redoc", include_in_schema=False)
    async def redoc() -> HTMLResponse:
        return get_redoc_html(
            openapi_url=OPENAPI_URL, title=f"{app.title} - ReDoc",
            redoc_js_url=f"{STATIC_URL}/redoc/redoc.standalone.js",
            redoc_favicon_url=f"{STATIC_URL}/swagger-ui/favicon-32x32.png",
            with_google_fonts=False)
