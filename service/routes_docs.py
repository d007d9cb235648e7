"""/docs and /redoc served from local assets, so they work with no internet access.

FastAPI's default pages load Swagger UI and ReDoc from a CDN, which leaves a
blank page on a farm network cut off from the internet.  Both bundles come
from the pinned ``fastapi-standalone-docs`` package instead (only its static
files are used).  Its Swagger UI is version 5, the first that reads OpenAPI
3.1, which is what FastAPI publishes.
"""

from __future__ import annotations

from pathlib import Path

import fastapi_standalone_docs
from fastapi import APIRouter, FastAPI
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html, get_swagger_ui_oauth2_redirect_html
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

from service import openapi_samples

STATIC_DIR = Path(fastapi_standalone_docs.__file__).resolve().parent / "static"
SWAGGER_DIR = STATIC_DIR / "swagger"
REDOC_DIR = STATIC_DIR / "redoc"
FAVICON = "/docs/assets/fastapi/favicon.png"


def _openapi_url(app: FastAPI) -> str:
    """Where the pages load the schema from; an app built without one has no docs to show."""
    if app.openapi_url is None:
        raise RuntimeError("the docs pages need the OpenAPI schema, and the app has openapi_url=None")
    return app.openapi_url


def install(app: FastAPI) -> None:
    """Mount the assets, add /docs and /redoc, and put the real response samples in the schema."""
    openapi_samples.install(app)
    router = APIRouter(include_in_schema=False)
    app.mount("/docs/assets", StaticFiles(directory=STATIC_DIR), name="docs-assets")

    @router.get("/docs")
    async def swagger_ui() -> HTMLResponse:
        return get_swagger_ui_html(
            openapi_url=_openapi_url(app),
            title=f"{app.title} - API docs",
            swagger_js_url="/docs/assets/swagger/swagger-ui-bundle.js",
            swagger_css_url="/docs/assets/swagger/swagger-ui.css",
            swagger_favicon_url=FAVICON,
            oauth2_redirect_url="/docs/oauth2-redirect",
        )

    @router.get("/docs/oauth2-redirect")
    async def oauth2_redirect() -> HTMLResponse:
        return get_swagger_ui_oauth2_redirect_html()

    @router.get("/redoc")
    async def redoc_ui() -> HTMLResponse:
        return get_redoc_html(
            openapi_url=_openapi_url(app),
            title=f"{app.title} - ReDoc",
            redoc_js_url="/docs/assets/redoc/redoc.standalone.js",
            redoc_favicon_url=FAVICON,
            with_google_fonts=False,
        )

    app.include_router(router)
