"""Request dependencies: a database session per request (engine made once per app, from its
Settings) and the bearer-token guard of mutating endpoints."""

from __future__ import annotations

import hmac
from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, HTTPException, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session

from service.settings import Settings

_bearer = HTTPBearer(auto_error=False, description="required on mutating endpoints when CATGAIT_API_TOKEN is set")


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def get_session(request: Request) -> Iterator[Session]:
    """One session per request; repository writes commit themselves, reads are rolled back at the end."""
    with request.app.state.sessions() as session:
        yield session


def cache_namespace(request: Request) -> str:
    """Distinguishes databases in the in-process hypervolume cache (tests run several apps)."""
    return request.app.state.cache_ns


def require_token(
    request: Request, credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]
) -> None:
    """401 unless the configured token is presented as `Authorization: Bearer <token>` (constant-time
    comparison); a no-op when no token is configured (the server then binds 127.0.0.1 by default)."""
    token = request.app.state.settings.api_token
    if not token:
        return
    given = credentials.credentials if credentials is not None and credentials.scheme.lower() == "bearer" else ""
    if not hmac.compare_digest(given.encode(), token.encode()):
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            detail="missing or wrong bearer token: send `Authorization: Bearer <CATGAIT_API_TOKEN>`",
            headers={"WWW-Authenticate": "Bearer"},
        )


SessionDep = Annotated[Session, Depends(get_session)]
SettingsDep = Annotated[Settings, Depends(get_settings)]
CacheNs = Annotated[str, Depends(cache_namespace)]
Authorized = Depends(require_token)
