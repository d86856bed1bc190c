"""Exception handlers: every 4xx is `{"detail": "<one line>"}` naming the field, id or rule; request
validation errors also list each field (`errors`). Storage errors map to HTTP status codes here, so
routes can let them propagate."""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI, Request, status
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from service.api.schemas import ErrorOut, ValidationErrorOut
from service.api.views import GenomesPruned
from service.api.views.fig16 import Fig16Unavailable
from service.jobs.spec import SpecError
from service.storage.repository import IllegalTransition, JobNotFound

_WHERE = {"body": "", "query": "query parameter ", "path": "path parameter ", "header": "header "}


def _field_message(err: dict[str, Any]) -> str:
    loc = [str(p) for p in err.get("loc", ())]
    msg = str(err.get("msg", "invalid")).removeprefix("Value error, ")
    if err.get("type") == "json_invalid":
        return f"request body is not valid JSON: {err.get('ctx', {}).get('error', msg)}"
    if loc and loc[0] in _WHERE:
        where, rest = _WHERE[loc[0]], loc[1:]
        if not rest:
            if loc[0] == "body" and err.get("type") == "value_error":
                return msg  # a model-level check: its message starts with the field it is about
            return f"request body: {msg}" if loc[0] == "body" else f"{where.strip()}: {msg}"
        return f"{where}{'.'.join(rest)}: {msg}"
    return f"{'.'.join(loc)}: {msg}" if loc else msg


def _error(code: int, detail: str, **extra: Any) -> JSONResponse:
    return JSONResponse({"detail": detail, **extra}, status_code=code)


async def _validation(_request: Request, exc: RequestValidationError) -> JSONResponse:
    errs = list(exc.errors())
    items = [
        {"loc": [p if isinstance(p, (str, int)) else str(p) for p in e.get("loc", ())],
         "msg": _field_message(e), "type": str(e.get("type", ""))}
        for e in errs
    ]
    detail = "; ".join(i["msg"] for i in items) or "invalid request"
    if items and all(i["type"] == "json_invalid" for i in items):  # not a JSON document at all: a bad request
        return _error(status.HTTP_400_BAD_REQUEST, detail)
    return _error(status.HTTP_422_UNPROCESSABLE_CONTENT, detail, errors=items)


async def _spec(_request: Request, exc: SpecError) -> JSONResponse:
    return _error(status.HTTP_422_UNPROCESSABLE_CONTENT, str(exc), errors=[])


async def _not_found(_request: Request, exc: JobNotFound) -> JSONResponse:
    return _error(status.HTTP_404_NOT_FOUND, str(exc).strip("'\""))


async def _pruned(_request: Request, exc: GenomesPruned) -> JSONResponse:
    return _error(status.HTTP_404_NOT_FOUND, str(exc).strip("'\""))


async def _no_fig16(_request: Request, exc: Fig16Unavailable) -> JSONResponse:
    return _error(status.HTTP_409_CONFLICT, str(exc))


async def _illegal(_request: Request, exc: IllegalTransition) -> JSONResponse:
    return _error(status.HTTP_409_CONFLICT, str(exc))


def install(app: FastAPI) -> None:
    app.add_exception_handler(RequestValidationError, _validation)  # type: ignore[arg-type]
    app.add_exception_handler(SpecError, _spec)  # type: ignore[arg-type]
    app.add_exception_handler(JobNotFound, _not_found)  # type: ignore[arg-type]
    app.add_exception_handler(GenomesPruned, _pruned)  # type: ignore[arg-type]
    app.add_exception_handler(IllegalTransition, _illegal)  # type: ignore[arg-type]
    app.add_exception_handler(Fig16Unavailable, _no_fig16)  # type: ignore[arg-type]


# OpenAPI `responses=` fragments shared by the routes
R404 = {404: {"model": ErrorOut, "description": "unknown job, generation or individual"}}
R422 = {422: {"model": ValidationErrorOut, "description": "invalid input; `detail` names the field"}}
R401 = {401: {"model": ErrorOut, "description": "bearer token missing or wrong (only when a token is set)"}}
R409 = {409: {"model": ErrorOut, "description": "the job's status does not allow this transition"}}
R409_FIG16 = {409: {"model": ErrorOut, "description": "not a cpg-gru job seeded with an initialised genome"}}
R400 = {400: {"model": ErrorOut, "description": "request body could not be decoded"}}
R413 = {413: {"model": ErrorOut, "description": "request body larger than the configured limit"}}
READ = {**R404, **R422}
WRITE = {**R401, **R404, **R413, **R422}
