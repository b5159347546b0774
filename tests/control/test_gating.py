"""Gating table: typed model, YAML/JSON round trips, validation, GateParams."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import companion
from companion.control import GateParams, GatingTableError, LandingParams
from companion.control.gating import (
    GateLimits,
    GatingTable,
    TargetZone,
    dump_gating_table,
    load_gating_table,
)


def _table() -> GatingTable:
    return GatingTable(zone=TargetZone(target_y_m=0.05, target_h_m=1.4, y_min_m=-0.1,
                                       y_max_m=0.2, h_min_m=1.2, h_max_m=1.6),
                       limits=GateLimits(max_yaw_err_rad=0.08, hold_s=1.5),
                       source={"study": "merged_zone", "seed": 7})


def test_shipped_table_loads_into_landing_params():
    """companion/data/gating_table.json loads and passes every LandingParams check (its
    zone lies inside the default abort limits)."""
    path = Path(companion.__file__).parent / "data" / "gating_table.json"
    gate = load_gating_table(path).to_gate_params()
    assert LandingParams(gate=gate).gate == gate


def test_defaults_match_gate_params():
    """The default table is exactly the default GateParams."""
    assert GatingTable().to_gate_params() == GateParams()


def test_to_gate_params():
    """Zone and limits become GateParams fields."""
    g = _table().to_gate_params()
    assert (g.target_y_m, g.target_h_m, g.zone_y_min_m, g.zone_h_max_m) == (0.05, 1.4, -0.1, 1.6)
    assert g.max_yaw_err_rad == 0.08
    assert g.hold_s == 1.5


def test_from_gate_params_round_trip():
    """GateParams → table → GateParams is the identity."""
    g = _table().to_gate_params()
    assert GatingTable.from_gate_params(g, study="x").to_gate_params() == g


@pytest.mark.parametrize("suffix", [".json", ".yaml", ".yml"])
def test_file_round_trip(tmp_path, suffix):
    """Writing and reading a table (JSON or YAML) gives it back unchanged."""
    path = tmp_path / f"gate{suffix}"
    dump_gating_table(_table(), path)
    assert load_gating_table(path) == _table()


def test_yaml_text():
    """A hand-written YAML table parses."""
    text = """
schema_version: 1
zone: {target_y_m: 0.0, target_h_m: 1.0, y_min_m: -0.2, y_max_m: 0.2, h_min_m: 0.8, h_max_m: 1.2}
limits: {hold_s: 0.5}
"""
    t = GatingTable.from_text(text, "yaml")
    assert t.zone.h_min_m == 0.8
    assert t.limits.hold_s == 0.5
    assert t.limits.max_roll_rad == 0.08


@pytest.mark.parametrize("mutate", [
    lambda d: d["zone"].update(target_y_m=0.5),              # target outside the zone
    lambda d: d["zone"].update(y_min_m=0.3),                 # min above max
    lambda d: d["zone"].update(h_min_m=-0.1),                # below the conductor
    lambda d: d["limits"].update(max_roll_rad=-0.1),         # negative limit
    lambda d: d["limits"].update(hold_s="long"),             # not a number
    lambda d: d.update(schema_version=2),                    # unknown version
    lambda d: d.update(extra_field=1),                       # unknown key
])
def test_invalid_tables_rejected(mutate):
    """Malformed tables raise GatingTableError (a ValueError)."""
    d = _table().model_dump(mode="json")
    mutate(d)
    with pytest.raises(GatingTableError):
        GatingTable.from_text(json.dumps(d), "json")


def test_non_finite_rejected():
    """NaN in a JSON table is refused."""
    with pytest.raises(GatingTableError):
        GatingTable.from_text('{"zone": {"target_h_m": NaN}}', "json")


def test_bad_syntax_and_suffix(tmp_path):
    """Unparsable text, unknown suffixes and missing files raise GatingTableError."""
    with pytest.raises(GatingTableError):
        GatingTable.from_text("{", "json")
    with pytest.raises(GatingTableError):
        GatingTable.from_text("a: [", "yaml")
    with pytest.raises(GatingTableError):
        load_gating_table(tmp_path / "gate.txt")
    with pytest.raises(GatingTableError):
        load_gating_table(tmp_path / "missing.json")
