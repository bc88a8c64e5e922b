"""Server settings: one pydantic-settings model, read from a TOML file and `HANDOVER_*` environment variables.

Built in `main` (or a test) and passed to `create_app(settings)`; nothing reads the environment at import
time, and `Settings(...)` itself takes only what it is given: `load_settings` adds the file
(`TomlConfigSettingsSource`) and the environment (`EnvSettingsSource`: lists and tables as JSON).
Precedence: explicit overrides > environment > TOML file > defaults. Every field is listed in docs/API.md
("Settings").
"""

from __future__ import annotations

import os
import re
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

import pydantic_settings
from pydantic import Field, SecretStr, ValidationError, field_validator
from pydantic_settings import BaseSettings, EnvSettingsSource, SettingsConfigDict, TomlConfigSettingsSource

from server.api_models import Mode

ENV_PREFIX = "HANDOVER_"
WEB_DIR = Path(__file__).resolve().parent.parent / "web"


class SettingsError(ValueError):
    """Settings that cannot be used; the message names the file, variable or field."""


class Settings(BaseSettings):
    model_config = SettingsConfigDict(extra="forbid", validate_assignment=True, env_prefix=ENV_PREFIX)

    # --- HTTP
    host: str = "127.0.0.1"  # loopback by default: expose deliberately
    port: int = Field(8000, ge=0, le=65535)
    allowed_origins: list[str] = Field(default_factory=list)  # WebSocket Origins besides the server's own
    web_dir: Path = WEB_DIR

    # --- study record
    database: Path = Path("data/handover.db")
    telemetry_flush_s: float = Field(0.25, gt=0, le=1.0)  # at most this much telemetry is lost on kill -9

    # --- Zenoh link
    server_id: str = ""  # empty: "server-<random>"
    zenoh_connect: list[str] = Field(default_factory=list)
    zenoh_listen: list[str] = Field(default_factory=list)
    zenoh_config_file: Path | None = None
    zenoh_enabled: bool = True  # off: REST/WS only (unit tests)

    # --- tokens (None: generated on first start, stored hashed)
    operator_token: SecretStr | None = None
    observer_token: SecretStr | None = None
    viewer_token: SecretStr | None = None

    # --- shared autonomy
    default_mode: Mode = Mode.ASSIST
    grace_period_s: float = Field(2.0, ge=0, le=30)  # auto: proposal -> execution unless vetoed
    proposal_expiry_s: float = Field(10.0, gt=0, le=600)  # assist: unanswered proposals expire
    reject_cooldown_s: float = Field(2.0, ge=0, le=60)  # no new proposal this long after "not now"
    reject_cooldown_growth: float = Field(1.0, ge=1, le=10)  # each further turn-down before a command: x this
    # no new proposal at a decision point turned down (reject / veto / expiry) until the timing classifier's
    # "go" probability fell below this and rose again; 0: off (the cooldown alone)
    proposal_rearm_p: float = Field(0.0, ge=0, lt=1)
    # a "go" less sure than this proposes nothing; None: the bundle's recommended floor per decision point
    # (its manifest's `proposal_floor`, policy/proposal_floor.py; 0 for a bundle without one and the
    # constant policy); a number overrides it for every decision point (0: off)
    proposal_min_confidence: float | None = Field(None, ge=0, le=1)
    max_prediction_age_s: float = Field(0.5, gt=0, le=0.5)  # never command from an older prediction
    heartbeat_period_s: float = Field(0.1, gt=0, le=0.25)

    # --- policy
    policy: Literal["bundle", "constant"] = "bundle"  # constant: always proposes (scripted studies, tests)
    model_path: Path | None = None  # None: policy.bundle.default_bundle_path()
    thresholds: dict[str, list[float]] = Field(default_factory=dict)  # override the bundle's, per classifier
    vote_window_s: float | None = Field(None, gt=0, le=10)
    models_dir: Path | None = None  # retrained bundles; None: `models/` next to the database
    retrain_threads: int = Field(
        1, ge=1, le=64
    )  # torch threads of a retraining job (the live loop shares the CPU)
    record_cameras: bool = False  # camera frames also as JPEG files in <database>.cameras/ (DATA.md)

    # --- streaming and scene
    ws_state_hz: float = Field(15.0, ge=10, le=60)
    ws_pose_hz: float = Field(15.0, ge=1, le=60)
    scene_enabled: bool = True
    scene_port: int = Field(0, ge=0, le=65535)
    scene_urdf_path: Path | None = (
        None  # a Fetch URDF (e.g. ROS fetch_description) for real meshes; needs yourdfpy
    )
    log_level: str = "INFO"

    @field_validator("zenoh_connect", "zenoh_listen")
    @classmethod
    def _endpoints(cls, value: list[str]) -> list[str]:
        for endpoint in value:
            if "/" not in endpoint:
                raise ValueError(
                    f"endpoint {endpoint!r}: expected <proto>/<address>, e.g. tcp/127.0.0.1:7447"
                )
        return value

    def resolved_models_dir(self) -> Path:
        return self.models_dir if self.models_dir is not None else Path(self.database).parent / "models"

    def own_origins(self, port: int | None = None) -> list[str]:
        port = self.port if port is None else port
        hosts = (
            {self.host, "127.0.0.1", "localhost"} if self.host in ("127.0.0.1", "localhost") else {self.host}
        )
        return sorted(f"http://{h}:{port}" for h in hosts)

    @classmethod
    def settings_customise_sources(
        cls, settings_cls, init_settings, env_settings, dotenv_settings, file_secret_settings
    ):
        """`Settings(...)` reads no file and no variable: `load_settings` adds those."""
        return (init_settings,)


class _Environment(EnvSettingsSource):
    """The `HANDOVER_*` variables of `env` (os.environ unless a test gives a mapping)."""

    def __init__(self, env: Mapping[str, str]):
        super().__init__(Settings)
        self.env_vars = {name.lower(): value for name, value in env.items()}  # as the source reads os.environ


# The database's one variable is HANDOVER_DATABASE (the `database` setting) for every command; the
# command-line tools once read HANDOVER_DB, which is refused rather than ignored, so nobody writes to
# the wrong file.
_OLD_DATABASE_VARIABLE = "HANDOVER_DB"


def _refuse_old_database_variable(env: Mapping[str, str]) -> None:
    if _OLD_DATABASE_VARIABLE in env:
        raise SettingsError(
            f"{_OLD_DATABASE_VARIABLE} is no longer read: the study database's variable is "
            f"{ENV_PREFIX}DATABASE (for serve, demo and every other command); rename it"
        )


def database_path(explicit: str | Path | None = None, env: Mapping[str, str] | None = None) -> Path:
    """The study database a command uses: `explicit` (--db), else HANDOVER_DATABASE, else the default."""
    env = os.environ if env is None else env
    _refuse_old_database_variable(env)
    if explicit is not None:
        return Path(explicit)
    return Path(env.get(f"{ENV_PREFIX}DATABASE") or Settings.model_fields["database"].default)


def load_settings(
    path: str | Path | None = None, env: Mapping[str, str] | None = None, **overrides: Any
) -> Settings:
    """Settings from `path` (TOML, flat keys; optional), then `env` (default os.environ), then `overrides`."""
    values: dict[str, Any] = {}
    if path is not None:
        try:
            Path(path).open("rb").close()  # the source skips a missing file; a named one must exist
            values.update(TomlConfigSettingsSource(Settings, toml_file=Path(path)).toml_data)
        except OSError as exc:
            raise SettingsError(f"settings file {str(path)!r}: {exc.strerror}") from None
        except tomllib.TOMLDecodeError as exc:
            raise SettingsError(f"settings file {str(path)!r}: {exc}") from None
    env = os.environ if env is None else env
    _refuse_old_database_variable(env)
    try:
        values.update(_Environment(env)())
    except pydantic_settings.SettingsError as exc:  # a list or table that is not JSON
        field = re.search(r'field "(\w+)"', str(exc))
        name = f"{ENV_PREFIX}{field.group(1).upper()}" if field else ENV_PREFIX + "*"
        raise SettingsError(f"{name}: expected JSON ({exc.__cause__ or exc})") from None
    values.update({k: v for k, v in overrides.items() if v is not None})
    unknown = sorted(set(values) - set(Settings.model_fields))
    if unknown:
        raise SettingsError(f"unknown setting(s) {', '.join(unknown)}; see docs/API.md for the list")
    try:
        return Settings(**values)
    except ValidationError as exc:
        problems = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors())
        raise SettingsError(f"invalid settings: {problems}") from None
