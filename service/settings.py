"""Service settings: environment (``TRAILERPLAN_*``) and ``trailerplan serve`` flags."""

from __future__ import annotations

import os
from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

__all__ = ["Settings"]


class Settings(BaseSettings):
    """Everything the service can be told; nothing is built until ``create_app`` runs."""

    model_config = SettingsConfigDict(env_prefix="TRAILERPLAN_", extra="ignore")

    host: str = "127.0.0.1"
    port: int = Field(8000, ge=1, le=65535)
    data_dir: Path = Path("data")
    database_url: str = Field("", description="sqlite:///PATH; default: sqlite under data_dir")
    workers: int = Field(default_factory=lambda: max(1, os.cpu_count() or 1), ge=1, le=64)
    queue_size: int = Field(16, ge=1, description="plans waiting or running before 503")
    max_body_bytes: int = Field(20_000_000, ge=1024)
    max_map_cells: int = Field(40_000_000, ge=100)
    max_map_features: int = Field(20_000, ge=1)
    default_time_limit: float = Field(5.0, gt=0)
    max_time_limit: float = Field(60.0, gt=0)
    api_key: str | None = None

    def sqlite_path(self) -> Path:
        """The SQLite file the database URL names."""
        url = self.database_url or f"sqlite:///{self.data_dir / 'trailerplan.db'}"
        if not url.startswith("sqlite:///"):
            raise ValueError(f"only sqlite:/// database URLs are supported, got {url!r}")
        return Path(url[len("sqlite:///") :])
