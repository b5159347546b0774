"""Figures are written and non-empty; the merged zone exports as a loadable gating table."""

from __future__ import annotations

import json

import numpy as np
import pytest

from companion.control import Strategy
from envelope.errors import ResultError
from envelope.gate import export_gate, export_success_map, largest_rectangle, merged_zone
from envelope.plots import plot_result
from tests.envelope.conftest import synthetic_result, tiny_study

PNG = b"\x89PNG\r\n\x1a\n"


def _zone_study(**kw):
    base = {"strategies": ["DLS", "TSLS"], "trials": 3, "wind": {"mean_km_h": [5.0, 10.0, 20.0]},
                "grid": {"y0_m": "-0.6:0.6:0.1", "z0_m": "1.5:2.5:0.25"}}
    return tiny_study(**{**base, **kw})


def _ok(s, w, kp, kd, z, y, k):
    half = {"DLS": 0.2, "TSLS": 0.45}[s] - 0.01 * w
    return abs(y) <= half + 1e-9 and z <= 2.26


def _assert_pngs(paths, names):
    assert {p.name for p in paths} == names
    for p in paths:
        data = p.read_bytes()
        assert data.startswith(PNG), p
        assert len(data) > 10_000, p


def test_map_figures_are_written(tmp_path, tiny_result):
    """A map study gives success maps, zone vs wind, DLS vs TSLS, merged zone, responses."""
    names = {"success_maps.png", "zone_vs_wind.png", "dls_vs_tsls.png", "merged_zone.png",
             "lateral_response.png"}
    _assert_pngs(plot_result(synthetic_result(_zone_study(), _ok), tmp_path / "a"), names)
    _assert_pngs(plot_result(tiny_result, tmp_path / "b"), names)


def test_gains_figures_are_written(tmp_path):
    """A gains sweep gives the score map, the best maps, the lateral responses."""
    st = _zone_study(strategies=["TSLS"], wind={"mean_km_h": [10.0]}, objective="align",
                     gains={"kp_y": "0.1:2.1:0.5", "kd_y": "0.01:0.61:0.2"})

    def ok(s, w, kp, kd, z, y, k):
        return abs(y) <= 0.1 * kp / (1 + kd) + 1e-9

    paths = plot_result(synthetic_result(st, ok), tmp_path)
    _assert_pngs(paths, {"gains_score.png", "gains_best_maps.png", "lateral_response.png",
                         "success_maps.png"})


def test_largest_rectangle():
    """The largest all-true rectangle, by area, with ties to the first found."""
    m = np.array([[0, 1, 1, 1, 0],
                  [1, 1, 1, 1, 0],
                  [0, 1, 1, 0, 0]], dtype=bool)
    assert largest_rectangle(m, np.ones(m.shape)) == (0, 1, 1, 3)
    w = np.ones(m.shape)
    w[2] = 10.0                                   # row 2 weighs more
    assert largest_rectangle(m, w) == (0, 2, 1, 2)
    assert largest_rectangle(np.zeros((2, 2), bool), np.ones((2, 2))) is None


def test_export_gate_control_format_loads_in_the_control_core(tmp_path):
    """export-gate writes the merged TSLS zone as the companion.control gating table."""
    from companion.control.gating import load_gating_table

    ds = synthetic_result(_zone_study(), _ok)
    path, zone = export_gate(ds, tmp_path / "gate.yaml")
    # TSLS: |y| <= 0.45 - 0.01 w at every wind (w = 20: 0.25), z <= 2.25
    assert (zone.y_min_m, zone.y_max_m) == pytest.approx((-0.2, 0.2))
    assert (zone.h_min_m, zone.h_max_m) == pytest.approx((1.5, 2.25))
    assert zone.target_y_m == pytest.approx(0.0)
    table = load_gating_table(path)
    gate = table.to_gate_params()
    assert gate.zone_y_max_m == pytest.approx(0.2)
    assert gate.zone_h_max_m == pytest.approx(2.25)
    assert gate.max_roll_rad == pytest.approx(0.08)       # the limits the study ran with
    assert table.source["strategy"] == "TSLS"
    assert table.source["winds_km_h"] == "5,10,20"


def test_export_gate_can_merge_a_subset_of_winds(tmp_path):
    """--max-wind-kmh 10 merges 5 and 10 km/h only: a wider zone, and the source says so."""
    from companion.control.gating import load_gating_table

    ds = synthetic_result(_zone_study(), _ok)
    path, zone = export_gate(ds, tmp_path / "g.json", max_wind_kmh=10.0)
    assert (zone.y_min_m, zone.y_max_m) == pytest.approx((-0.3, 0.3))   # |y| <= 0.35
    assert load_gating_table(path).source["winds_km_h"] == "5,10"
    with pytest.raises(ResultError, match="at most 1"):
        merged_zone(ds, "TSLS", max_wind_kmh=1.0)


def test_exports_load_in_the_companion_service(tmp_path):
    """The gating table and the success map load through companion.gating (the service)."""
    from companion.gating import load_gating_table, load_success_map

    ds = synthetic_result(_zone_study(), _ok)
    path, zone = export_gate(ds, tmp_path / "gate.json", strategy="DLS")
    table = load_gating_table(path)
    assert table.to_gate_params().zone_y_min_m == pytest.approx(zone.y_min_m)
    assert table.source["placeholder"] is False
    smap = load_success_map(export_success_map(ds, tmp_path / "map.json"))
    est = smap.estimate(Strategy.TSLS, 0.0, 2.0, 10 / 3.6)
    assert est.probability == pytest.approx(1.0)
    assert est.trials == pytest.approx(3.0)
    assert not est.placeholder
    far = smap.estimate(Strategy.DLS, 0.6, 2.0, 20 / 3.6)
    assert far.probability == pytest.approx(0.0)
    assert json.loads((tmp_path / "map.json").read_text())["format"] == "linelander-success-map"


def test_export_gate_refuses_an_empty_zone():
    """No state at 100 % at every wind: a clear error, no file."""
    ds = synthetic_result(_zone_study(), lambda *a: False)
    with pytest.raises(ResultError, match="no state reaches 100"):
        merged_zone(ds, "TSLS")
