"""Service settings: one place, read from the environment (prefix CATGAIT_) or passed explicitly."""

from __future__ import annotations

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    """Everything the service, the runner and the CLI can be configured with.

    Defaults give the embedded setup: SQLite in the current directory, a local runner, local Ray.
    """

    model_config = SettingsConfigDict(env_prefix="CATGAIT_", extra="ignore")

    db_url: str = Field("sqlite:///catgait.sqlite", description="SQLAlchemy URL (sqlite or postgresql)")
    lease_seconds: float = Field(30.0, gt=0, description="how long a runner owns a job without heartbeat")
    heartbeat_seconds: float = Field(5.0, gt=0, description="how often the runner renews its lease")
    poll_seconds: float = Field(1.0, gt=0, description="how often an idle runner looks for work")
    api_token: str | None = Field(None, description="bearer token for mutating endpoints (None: open)")
    host: str = "127.0.0.1"
    port: int = Field(8000, ge=0, le=65535)
    ray_address: str | None = Field(None, description="existing Ray cluster; None starts a local one")
    cpus: int | None = Field(None, ge=1, description="CPUs for local evaluation (None: all)")
    ray_chunk_size: int = Field(
        1, ge=1, description="Ray evaluator: at most this many evaluations per actor call (less driver time per result)"
    )
    ray_node_dispatch: bool = Field(
        False, description="Ray evaluator: one actor per node, sent its share in one call, results back in batches"
    )
    keep_every_k: int = Field(50, ge=1, description="default genome retention for new jobs")
    runner_id: str | None = Field(None, description="lease owner name (None: host:pid:random)")
    # REST API
    cors_origins: list[str] = Field(
        default_factory=list, description="origins allowed by CORS (JSON list); empty: no CORS headers at all"
    )
    cache_dir: str | None = Field(
        None, description="directory for cached per-individual analyses and replays (None: memory only)"
    )
    max_body_bytes: int = Field(1_048_576, ge=1024, description="request bodies above this size get 413")
