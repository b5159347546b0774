"""Request and response models of the panel layer (the service's own are in companion.api)."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, StrictStr

__all__ = ["ConfigView", "Geometry", "LoginRequest", "PanelLimits", "RecordDetail",
           "SelectRequest", "SessionView", "StartRequest", "SuccessGrid"]


def _json_integer(v: Any) -> Any:
    """JSON's integer: a number without fraction (19.0 too), never a string or a boolean."""
    if isinstance(v, (bool, str)):
        raise ValueError("must be a JSON integer")
    return v


class _In(BaseModel):
    model_config = ConfigDict(extra="forbid")


class LoginRequest(_In):
    token: StrictStr = Field(min_length=1, max_length=256)


class StartRequest(_In):
    strategy: Literal["TSLS", "DLS"] = "TSLS"


class SelectRequest(_In):
    conductor_id: Annotated[int | None, BeforeValidator(_json_integer)] = Field(
        None, ge=0, le=65535)
    """None: follow the nearest conductor."""


class SessionView(BaseModel):
    authenticated: bool


class Geometry(BaseModel):
    """What the y–z view draws, cable frame (y right of the conductor, h above it), m."""

    legs_half_width_m: float
    legs_top_h_m: float
    legs_mouth_h_m: float
    cable_radius_m: float
    target_y_m: float
    target_h_m: float
    zone_y_min_m: float
    zone_y_max_m: float
    zone_h_min_m: float
    zone_h_max_m: float
    ready_y_min_m: float
    ready_y_max_m: float
    ready_h_min_m: float
    ready_h_max_m: float


class PanelLimits(BaseModel):
    """The limits the page judges its readouts and its own data by (from the settings)."""

    heartbeat_timeout_s: float
    """MAVLink readout red when the autopilot heartbeat is older (watchdog limit)."""
    cable_stale_s: float
    """Cable-pose readout red when the pose is older (watchdog limit)."""
    tick_max_age_s: float
    """The control loop's last tick older than this: everything shown is stale."""
    receive_stale_s: float
    """No WebSocket message for this long: everything shown is stale."""


class SuccessGrid(BaseModel):
    """The success map of one strategy at one wind, on its (y0, z0) grid."""

    strategy: str
    wind_m_s: float | None
    placeholder: bool
    y0_m: list[float]
    z0_m: list[float]
    probability: list[list[float | None]]
    """[z index][y index]; None where the map has no data at this wind."""


class ConfigView(BaseModel):
    """The effective settings, read-only (secrets masked)."""

    settings: dict[str, Any]
    gating_table: str
    gating_table_placeholder: bool
    success_map: str
    success_map_placeholder: bool
    panel: dict[str, Any]


class RecordDetail(BaseModel):
    """One flight record: its summary, result, decisions and (up to ``limit``) ticks."""

    record_id: str
    result: dict[str, Any]
    decisions: list[dict[str, Any]]
    ticks: list[dict[str, Any]]
    ticks_total: int
