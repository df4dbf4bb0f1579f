"""The explorer: ``GET /explorer``, a static page over the API (``service/static/explorer``)."""
from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import FileResponse

router = APIRouter()

PAGE = Path(__file__).resolve().parent.parent / "static" / "explorer" / "index.html"


@router.get("/explorer", include_in_schema=False)
def explorer() -> FileResponse:
    """The page; it reads ``?manipulator=REF`` itself and calls the API from the browser.

    Every script and style it loads is under ``/static/explorer/``: it works
    offline and no request leaves the server it came from.
    """
    return FileResponse(PAGE, media_type="text/html")
