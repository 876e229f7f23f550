"""Service settings, read from the environment (prefix ``REACHGRASP_``) by pydantic-settings.

Every limit here is enforced by the routes with a 413 (sizes: upload bytes, faces, grasp list, batch) or a 422
(values: steps, n_grasps, timeout) whose problem body names the limit's setting.
"""

from __future__ import annotations

import os
from functools import cached_property
from pathlib import Path
from typing import Annotated

from pydantic import AliasChoices, Field, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

__all__ = ["Settings", "default_data_dir"]


def default_data_dir() -> Path:
    """``$XDG_DATA_HOME/reachgrasp`` (default ``~/.local/share/reachgrasp``): user data, not a cache directory."""
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "reachgrasp"


class Settings(BaseSettings):
    """All settings; each field is the environment variable ``REACHGRASP_<NAME>`` (listed in the README)."""

    model_config = SettingsConfigDict(env_prefix="REACHGRASP_", extra="ignore", frozen=True)

    host: str = Field("127.0.0.1", description="Address `reachgrasp serve` binds to.")
    port: int = Field(8000, ge=0, le=65535, description="Port `reachgrasp serve` listens on.")
    data_dir: Path = Field(default_factory=default_data_dir,
                           description="Meshes, scenes, job records and results (user data) plus the SDF cache.")
    workers: int = Field(default_factory=lambda: max(1, os.cpu_count() or 1), ge=1, le=64,
                         description="Runner processes of the embedded job backend (default: one per core).")
    warmup_robots: Annotated[list[str], NoDecode] = Field(
        default_factory=lambda: ["fetch"],
        description="Robots each runner loads (and compiles kernels for) at start; comma-separated.")
    api_keys: Annotated[list[str], NoDecode] = Field(
        default_factory=list, repr=False, description="Bearer API keys, comma-separated; empty = no authentication.")
    max_upload_bytes: int = Field(64 * 1024 * 1024, ge=1, description="Largest mesh upload (413 beyond).")
    max_faces: int = Field(200_000, ge=1, description="Most faces of an uploaded mesh (413 beyond).")
    max_rank_grasps: int = Field(10_000, ge=1, description="Most grasps in one rank request (413 beyond).")
    max_batch: int = Field(16, ge=1, description="Most plans in one batch request (413 beyond).")
    max_steps: int = Field(200_000, ge=1, description="Largest `steps` of a plan request (422 beyond).")
    max_n_grasps: int = Field(200, ge=1, description="Largest `n_grasps` of a plan request (422 beyond).")
    max_timeout_s: float = Field(3600.0, gt=0, description="Largest `timeout_s`; also the time limit of a job without one.")
    redis_url: str | None = Field(
        None, validation_alias=AliasChoices("REDIS_URL", "REACHGRASP_REDIS_URL"),
        description="Redis of the worker backend (`reachgrasp worker`); unset = the embedded runners. "
                    "Read from `REDIS_URL` (or `REACHGRASP_REDIS_URL`).")
    max_attempts: int = Field(2, ge=1, description="Runs of a job interrupted by a server restart or a runner crash.")
    retry_after_s: int = Field(1, ge=0, description="`Retry-After` (s) sent with 202 responses.")
    page_size: int = Field(50, ge=1, le=1000, description="Default page size of `GET /v1/jobs`.")
    max_robot_upload_bytes: int = Field(64 * 1024 * 1024, ge=1, description="Largest robot package archive (413 beyond).")
    max_robot_files: int = Field(2000, ge=1, description="Most members of a robot package archive (413 beyond).")
    max_robot_unpacked_bytes: int = Field(512 * 1024 * 1024, ge=1,
                                          description="Largest unpacked size of a robot package (413 beyond).")
    max_robot_ratio: float = Field(100.0, gt=1, description="Largest decompression ratio of a robot package archive "
                                                            "or of one of its members over 1 MiB (422 beyond: a zip bomb).")
    robot_srdf_samples: int = Field(10000, ge=1, description="Random configurations of the self-collision matrix "
                                                            "generated for a robot package without an SRDF.")
    robot_chunk_size: int = Field(0, ge=0, description="Grid poses per chunk of a new robot's reachability build "
                                                      "(0: the core's default, as `reachgrasp reachability build`).")

    @field_validator("warmup_robots", "api_keys", mode="before")
    @classmethod
    def _split(cls, v: object) -> object:
        if isinstance(v, str):
            return [s.strip() for s in v.split(",") if s.strip()]
        return v

    @cached_property
    def auth_enabled(self) -> bool:
        return bool(self.api_keys)
