"""Deployment settings (environment variables with the PAWS_ prefix), separate from run configs."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from storage.paths import DEFAULT_DATA_DIR


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="PAWS_", extra="ignore")

    admin_token: Optional[str] = Field(
        default=None, description="Token for admin routes; a random one is made (and logged) if unset.")
    host: str = Field(default="127.0.0.1", description="Bind address; loopback unless you mean it.")
    port: int = Field(default=8000, ge=1, le=65535)
    data_dir: Path = Field(default=DEFAULT_DATA_DIR, description="The data folder (PAWS_DATA_DIR).")
    database_url: Optional[str] = Field(
        default=None, description="The label store (PAWS_DATABASE_URL): postgresql+psycopg://USER:PASSWORD@HOST:PORT/NAME "
                                  "for a PostgreSQL database shared by several servers; default: the SQLite file "
                                  "paws.sqlite in the data folder.")
    lease_s: float = Field(default=300.0, gt=0, description="How long a pair handed out stays reserved.")
    max_body_bytes: int = Field(default=1024 * 1024, ge=1, le=2**40,
                                description="Largest request body accepted (413 above it).")
    web_dir: Optional[Path] = Field(default=None, description="Static web files (default: the installed `web` package).")
