"""Gating table: the TSLS intermediate-target zone and gate limits, as a typed file.

The envelope study writes it (the merged 100 % zone over every wind, plus the limits it
validated); the companion loads it and builds :class:`~companion.control.params.GateParams`
from it. YAML and JSON carry the same structure::

    schema_version: 1
    zone:   {target_y_m: 0.0, target_h_m: 1.2,
             y_min_m: -0.15, y_max_m: 0.15, h_min_m: 1.05, h_max_m: 1.35}
    limits: {max_y_rate_m_s: 0.1, max_h_rate_m_s: 0.1, max_along_rate_m_s: 0.2,
             max_roll_rad: 0.08, max_roll_rate_rad_s: 0.08, max_yaw_err_rad: 0.1,
             max_yaw_rate_rad_s: 0.1, hold_s: 1.0}
    source: {study: merged_zone, winds_km_h: "5,10,15,20", seed: 1234}   # free provenance

Parsing is pure (:meth:`GatingTable.from_text`). :func:`load_gating_table` and
:func:`dump_gating_table` read and write a file; PyYAML is imported only when a YAML file
is read or written, so importing the control core never pulls it in.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from companion.control.errors import GatingTableError, ParameterError
from companion.control.params import GateParams

__all__ = ["GateLimits", "GatingTable", "TargetZone", "dump_gating_table", "load_gating_table"]

_FINITE = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


class TargetZone(BaseModel):
    """Intermediate target and target zone, cable frame (y right, h above the conductor), m."""

    model_config = _FINITE

    target_y_m: float = 0.0
    target_h_m: float = Field(1.2, gt=0.0)
    y_min_m: float = -0.15
    y_max_m: float = 0.15
    h_min_m: float = Field(1.05, gt=0.0)
    h_max_m: float = Field(1.35, gt=0.0)

    @model_validator(mode="after")
    def _ordered(self) -> TargetZone:
        if not (self.y_min_m < self.y_max_m and self.h_min_m < self.h_max_m):
            raise ValueError("zone bounds must satisfy y_min_m < y_max_m and h_min_m < h_max_m")
        if not (self.y_min_m <= self.target_y_m <= self.y_max_m
                and self.h_min_m <= self.target_h_m <= self.h_max_m):
            raise ValueError("the target must lie inside the zone")
        return self


class GateLimits(BaseModel):
    """Gate limits (all > 0) and the hold time (>= 0)."""

    model_config = _FINITE

    max_y_rate_m_s: float = Field(0.10, gt=0.0)
    max_h_rate_m_s: float = Field(0.10, gt=0.0)
    max_along_rate_m_s: float = Field(0.20, gt=0.0)
    max_roll_rad: float = Field(0.08, gt=0.0)
    max_roll_rate_rad_s: float = Field(0.08, gt=0.0)
    max_yaw_err_rad: float = Field(0.10, gt=0.0)
    max_yaw_rate_rad_s: float = Field(0.10, gt=0.0)
    hold_s: float = Field(1.0, ge=0.0)


class GatingTable(BaseModel):
    """The gating table file (schema version 1)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    schema_version: Literal[1] = 1
    zone: TargetZone = TargetZone()
    limits: GateLimits = GateLimits()
    source: dict[str, str | int | float | bool] = Field(default_factory=dict)
    """Provenance written by the study (study name, winds, seed, date, ...)."""

    def to_gate_params(self) -> GateParams:
        """The :class:`GateParams` the state machine uses."""
        z, lim = self.zone, self.limits
        try:
            return GateParams(
                target_y_m=z.target_y_m, target_h_m=z.target_h_m, zone_y_min_m=z.y_min_m,
                zone_y_max_m=z.y_max_m, zone_h_min_m=z.h_min_m, zone_h_max_m=z.h_max_m,
                **lim.model_dump())
        except ParameterError as exc:       # pragma: no cover - the model validates first
            raise GatingTableError(str(exc)) from exc

    @classmethod
    def from_gate_params(cls, gate: GateParams, **source: str | int | float | bool
                         ) -> GatingTable:
        """The table describing ``gate`` (what the study writes)."""
        try:
            return cls(
                zone=TargetZone(target_y_m=gate.target_y_m, target_h_m=gate.target_h_m,
                                y_min_m=gate.zone_y_min_m, y_max_m=gate.zone_y_max_m,
                                h_min_m=gate.zone_h_min_m, h_max_m=gate.zone_h_max_m),
                limits=GateLimits(**{f: getattr(gate, f) for f in GateLimits.model_fields}),
                source=source)
        except ValidationError as exc:
            raise GatingTableError(f"gate parameters cannot be written as a table: {exc}"
                                   ) from exc

    @classmethod
    def from_text(cls, text: str, fmt: Literal["json", "yaml"]) -> GatingTable:
        """Parse and validate a table from JSON or YAML text."""
        if fmt == "json":
            try:
                data = json.loads(text)
            except json.JSONDecodeError as exc:
                raise GatingTableError(f"invalid gating table JSON: {exc}") from exc
        elif fmt == "yaml":
            import yaml  # only when a YAML table is actually read

            try:
                data = yaml.safe_load(text)
            except yaml.YAMLError as exc:
                raise GatingTableError(f"invalid gating table YAML: {exc}") from exc
        else:
            raise GatingTableError(f"unknown gating-table format {fmt!r}")
        try:
            return cls.model_validate(data)
        except ValidationError as exc:
            raise GatingTableError(f"invalid gating table: {exc}") from exc

    def to_text(self, fmt: Literal["json", "yaml"]) -> str:
        """Serialise to JSON or YAML text."""
        data = self.model_dump(mode="json")
        if fmt == "json":
            return json.dumps(data, indent=2) + "\n"
        if fmt == "yaml":
            import yaml

            return yaml.safe_dump(data, sort_keys=False)
        raise GatingTableError(f"unknown gating-table format {fmt!r}")


def _fmt_of(path: Path) -> Literal["json", "yaml"]:
    suffix = path.suffix.lower()
    if suffix == ".json":
        return "json"
    if suffix in (".yaml", ".yml"):
        return "yaml"
    raise GatingTableError(f"{path}: a gating table must be .json, .yaml or .yml")


def load_gating_table(path: str | Path) -> GatingTable:
    """Read a gating table (format from the suffix); raises :class:`GatingTableError`."""
    p = Path(path)
    fmt = _fmt_of(p)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise GatingTableError(f"{p}: cannot read gating table: {exc}") from exc
    return GatingTable.from_text(text, fmt)


def dump_gating_table(table: GatingTable, path: str | Path) -> None:
    """Write a gating table (format from the suffix)."""
    p = Path(path)
    try:
        p.write_text(table.to_text(_fmt_of(p)), encoding="utf-8")
    except OSError as exc:
        raise GatingTableError(f"{p}: cannot write gating table: {exc}") from exc
