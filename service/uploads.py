"""Reading the two bodies ``POST /v1/terrains`` takes: JSON, or a multipart DEM upload.

FastAPI binds one body type per route, so the terrain route reads the request
itself; this module does that parsing (with the same problem+json errors a
bound body gets) and describes both bodies in the OpenAPI schema.
"""

from __future__ import annotations

import copy
import json
from typing import Any

from fastapi import Request
from fastapi.exceptions import RequestValidationError
from pydantic import BaseModel, ValidationError
from starlette.datastructures import UploadFile

from core.windfile import WindFileFormat
from service.errors import too_large
from service.schemas import TerrainCreate, TerrainUploadForm, WindFieldIn

#: The setting that caps a DEM file's size.
UPLOAD_SETTING = "DOWNWIND_MAX_UPLOAD_BYTES"

#: Read the uploaded file in pieces of this size, so the cap is checked as it streams.
_CHUNK = 1024 * 1024
#: Most form fields a DEM upload may have (the file and the parameters, with room to spare).
_MAX_FIELDS = 32
#: Room on top of DOWNWIND_MAX_UPLOAD_BYTES for the form fields and multipart framing.
FORM_SLACK_BYTES = 1024 * 1024


def is_multipart(request: Request) -> bool:
    """Whether the request carries ``multipart/form-data``."""
    return request.headers.get("content-type", "").lower().startswith("multipart/form-data")


def is_json(request: Request) -> bool:
    """Whether the request is JSON (or says nothing about its type, as curl -d does not)."""
    ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
    return ctype in ("", "application/json") or ctype.endswith("+json")


def _validation_error(exc: ValidationError, prefix: tuple[str, ...] = ("body",)) -> RequestValidationError:
    return RequestValidationError(
        [
            {**e, "loc": (*prefix, *e.get("loc", ()))}
            for e in exc.errors(include_url=False, include_input=False)
        ]
    )


async def json_terrain(request: Request) -> TerrainCreate:
    """The JSON body as a :class:`TerrainCreate`; 422 ``invalid_request`` listing the fields otherwise."""
    body = await request.body()
    try:
        return TerrainCreate.model_validate_json(body)
    except ValidationError as exc:
        raise _validation_error(exc) from exc


async def _read_capped(upload: UploadFile, max_bytes: int) -> bytes:
    chunks: list[bytes] = []
    total = 0
    while True:
        chunk = await upload.read(_CHUNK)
        if not chunk:
            return b"".join(chunks)
        total += len(chunk)
        if total > max_bytes:
            raise too_large("the uploaded file has more than", max_bytes, "bytes", max_bytes, UPLOAD_SETTING)
        chunks.append(chunk)


async def dem_upload(request: Request, max_bytes: int) -> tuple[bytes, TerrainUploadForm]:
    """The raster's bytes (at most ``max_bytes``, else 413 ``too_large``) and the form fields.

    An empty form field counts as absent (clients send ``""`` for "default"),
    and ``nofly`` is a JSON array in a string field.
    """
    form = await request.form(max_files=1, max_fields=_MAX_FIELDS)
    try:
        upload = form.get("file")
        if upload is None:
            raise RequestValidationError(
                [{"type": "missing", "loc": ("body", "file"), "msg": "Field required (the DEM file)"}]
            )
        if isinstance(upload, UploadFile):
            data = await _read_capped(upload, max_bytes)
        else:  # sent as a plain field: its text is the file
            data = upload.encode()
            if len(data) > max_bytes:
                raise too_large("the file has", len(data), "bytes", max_bytes, UPLOAD_SETTING)
        fields: dict[str, Any] = {}
        for key, value in form.multi_items():
            if key == "file":
                continue
            if isinstance(value, UploadFile):
                raise RequestValidationError(
                    [{"type": "string_type", "loc": ("body", key), "msg": "a form field, not a file"}]
                )
            if value.strip() == "":
                continue
            fields[key] = value
        if "nofly" in fields:
            try:
                fields["nofly"] = json.loads(fields["nofly"])
            except ValueError as exc:
                raise RequestValidationError(
                    [{"type": "json_invalid", "loc": ("body", "nofly"), "msg": f"not JSON: {exc}"}]
                ) from exc
            except RecursionError:  # "[[[[..." nested past the parser's stack: not a list of volumes
                raise RequestValidationError(
                    [{"type": "json_invalid", "loc": ("body", "nofly"), "msg": "nested too deeply"}]
                ) from None
        try:
            params = TerrainUploadForm.model_validate(fields)
        except ValidationError as exc:
            raise _validation_error(exc) from exc
    finally:
        await form.close()
    return data, params


# ------------------------------------------------------------------------------------------- OpenAPI


def _inline(schema: dict[str, Any]) -> dict[str, Any]:
    """A pydantic JSON schema with its ``$defs`` inlined (the route's body is not a bound model,
    so nothing else puts them in the document's components)."""
    defs = schema.pop("$defs", {})

    def walk(node: Any) -> Any:
        if isinstance(node, dict):
            ref = node.get("$ref")
            if isinstance(ref, str) and ref.startswith("#/$defs/"):
                return walk(copy.deepcopy(defs[ref.removeprefix("#/$defs/")]))
            return {k: walk(v) for k, v in node.items()}
        if isinstance(node, list):
            return [walk(v) for v in node]
        return node

    return walk(schema)


def _schema(model: type[BaseModel]) -> dict[str, Any]:
    return _inline(model.model_json_schema())


def terrain_request_body() -> dict[str, Any]:
    """``openapi_extra`` for ``POST /v1/terrains``: the two bodies it takes, a height field as JSON
    (``TerrainCreate``) and a DEM as ``multipart/form-data`` (``TerrainUpload``), whose schemas
    :func:`install_openapi` puts in the document's components.

    It also declares the optional ``X-Request-ID`` header that every route takes (api.md
    "Conventions"): a code generator needs one optional parameter here to import its "unset" type,
    which openapi-python-client 0.29 uses in the signature of a two-media-type body without
    importing it otherwise (tests/clients/test_client_contract.py generates and uses that client).
    """
    return {
        "parameters": [
            {
                "name": "X-Request-ID",
                "in": "header",
                "required": False,
                "description": "An id for this request, echoed in the response and the logs: 1-128 of "
                "`A-Z a-z 0-9 . _ : -`; any other value, or none, is replaced by one the service makes.",
                "schema": {"type": "string"},
            }
        ],
        "requestBody": {
            "required": True,
            "description": "A height field as JSON, or a DEM (GeoTIFF or ESRI ASCII grid) as "
            "`multipart/form-data`: the raster in `file`, the parameters as form fields.",
            "content": {
                "application/json": {"schema": {"$ref": "#/components/schemas/TerrainCreate"}},
                "multipart/form-data": {
                    "schema": {"$ref": "#/components/schemas/TerrainUpload"},
                    "encoding": {"file": {"contentType": "application/octet-stream"}},
                },
            },
        },
    }


def install_openapi(app) -> None:
    """Add the terrain route's two body schemas to the app's OpenAPI components."""
    original = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is not None:
            return app.openapi_schema
        spec = original()
        schemas = spec.setdefault("components", {}).setdefault("schemas", {})
        body = TerrainCreate.model_json_schema(ref_template="#/components/schemas/{model}")
        for name, sub in body.pop("$defs", {}).items():
            schemas.setdefault(name, sub)
        schemas["TerrainCreate"] = body
        schemas["TerrainUpload"] = _upload_form_schema()
        return spec

    app.openapi = openapi


def _upload_form_schema() -> dict[str, Any]:
    form = _schema(TerrainUploadForm)
    form["properties"]["nofly"] = {
        "type": "string",
        "description": "No-fly volumes as a JSON array of NoFlyVolume objects (see the JSON body's `nofly`).",
    }
    form["properties"] = {
        "file": {
            "type": "string",
            "format": "binary",
            "description": "The DEM: a GeoTIFF or an ESRI ASCII grid (heights in metres).",
        },
        **form["properties"],
    }
    form["required"] = ["file"]
    form["title"] = "TerrainUpload"
    form.pop("examples", None)
    return form


async def json_wind_field(request: Request) -> WindFieldIn:
    """The JSON body as a :class:`WindFieldIn`; 422 ``invalid_request`` listing the fields otherwise."""
    body = await request.body()
    try:
        return WindFieldIn.model_validate_json(body)
    except ValidationError as exc:
        raise _validation_error(exc) from exc


async def wind_file_upload(request: Request, max_bytes: int) -> bytes:
    """The bytes of a multipart wind file (field ``file``; at most ``max_bytes``, else 413)."""
    form = await request.form(max_files=1, max_fields=_MAX_FIELDS)
    try:
        upload = form.get("file")
        if not isinstance(upload, UploadFile):
            raise RequestValidationError(
                [
                    {
                        "type": "missing",
                        "loc": ("body", "file"),
                        "msg": "Field required (the NetCDF or GRIB file)",
                    }
                ]
            )
        return await _read_capped(upload, max_bytes)
    finally:
        await form.close()


def wind_file_format(data: bytes) -> WindFileFormat | None:
    """``netcdf`` (classic or HDF5-based) or ``grib`` from a file's first bytes; None for neither."""
    if data[:3] == b"CDF" or data[:8] == b"\x89HDF\r\n\x1a\n":
        return "netcdf"
    if data[:4] == b"GRIB":
        return "grib"
    return None
