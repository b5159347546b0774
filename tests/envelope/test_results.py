"""Result files: NetCDF through xarray with coordinates, statistics and the configuration."""

from __future__ import annotations

import json

import numpy as np
import pytest
import xarray as xr

from envelope.results import cell_areas_m2, load_result, study_of, wilson_interval, write_result
from tests.envelope.conftest import synthetic_result, tiny_study


def test_netcdf_opens_with_xarray_and_carries_its_configuration(tiny_result):
    """The file opens with plain xarray; attributes hold the study, seed, hash, version."""
    with xr.open_dataset(tiny_result, engine="h5netcdf") as ds:
        assert {"y0", "z0", "wind", "strategy"} <= set(ds.coords)
        assert "kp" not in ds.coords
        for v in ("success_rate", "trials", "wilson_low", "wilson_high", "failures",
                  "align_time_s", "zone_area_m2", "merged_zone", "trial_outcome"):
            assert v in ds.data_vars
        assert ds["success_rate"].dims == ("strategy", "wind", "z0", "y0")
        assert list(ds["strategy"].values) == ["DLS", "TSLS"]
        assert ds.attrs["seed"] == 7
        assert ds.attrs["project_version"] == "0.1.0"
        assert len(ds.attrs["config_sha256"]) == 64
        assert json.loads(ds.attrs["versions"])["numpy"]
        stored = study_of(ds)
    assert stored == tiny_study()
    assert stored.config_hash() == load_result(tiny_result).attrs["config_sha256"]


def test_cell_statistics_are_consistent(tiny_result):
    """success_rate = successes / trials, inside its Wilson bounds; failures count checks
    of failed contacts only; outcome counts add up to the trials."""
    ds = load_result(tiny_result)
    rate = ds["success_rate"].values
    np.testing.assert_allclose(rate, ds["successes"] / ds["trials"])
    assert (ds["wilson_low"].values <= rate + 1e-12).all()
    assert (rate <= ds["wilson_high"].values + 1e-12).all()
    assert (ds["outcomes"].sum("outcome") == ds["trials"]).all()
    assert (ds["failures"].max("check") <= ds["outcomes"].sel(outcome="FAILED")).all()
    assert (ds["trials"] == 2).all()


def test_wilson_interval_reference_values():
    """95 % Wilson bounds of 10/10 and 5/10 (tabulated), and [0, 1] with no trials."""
    lo, hi = wilson_interval(np.array([10, 5, 0]), np.array([10, 10, 0]))
    np.testing.assert_allclose(lo[:2], [0.722467, 0.236593], atol=1e-6)
    np.testing.assert_allclose(hi[:2], [1.0, 0.763407], atol=1e-6)
    assert (lo[2], hi[2]) == (0.0, 1.0)


def test_zone_areas_and_the_merged_zone(tmp_path):
    """Zone area = 100 % cells × cell area; the merged zone is 100 % at every wind."""
    st = tiny_study(strategies=["TSLS"], trials=3, wind={"mean_km_h": [5.0, 20.0]},
                    grid={"y0_m": "-0.4:0.4:0.1", "z0_m": "1.5:2.5:0.5"})

    def ok(s, w, kp, kd, z, y, k):
        return abs(y) <= (0.35 if w < 10 else 0.15) + 1e-9 and (z < 2.4 or k < 2)

    ds = synthetic_result(st, ok)
    area = cell_areas_m2(np.asarray(st.grid.y0_m), np.asarray(st.grid.z0_m))
    assert area.shape == (3, 9)
    assert area[0, 0] == pytest.approx(0.05)
    # wind 5: |y| <= 0.3 (7 columns) at z 1.5 and 2.0 (z 2.5 has a failed trial)
    assert float(ds["zone_area_m2"].sel(strategy="TSLS", wind=5.0)) == pytest.approx(7 * 2 * 0.05)
    assert float(ds["zone_area_m2"].sel(strategy="TSLS", wind=20.0)) == pytest.approx(3 * 2 * 0.05)
    merged = ds["merged_zone"].sel(strategy="TSLS").values
    assert merged.sum() == 6
    assert merged[2].sum() == 0
    assert float(ds["merged_zone_area_m2"].sel(strategy="TSLS")) == pytest.approx(6 * 0.05)
    back = load_result(write_result(ds, tmp_path / "s.nc"))
    xr.testing.assert_identical(back, ds)


def test_a_foreign_file_is_refused(tmp_path):
    """A NetCDF without our format attribute, or a missing file, is a ResultError."""
    from envelope.errors import ResultError

    p = tmp_path / "other.nc"
    xr.Dataset({"a": ("x", [1, 2])}).to_netcdf(p, engine="h5netcdf")
    with pytest.raises(ResultError, match="not a linelander"):
        load_result(p)
    with pytest.raises(ResultError, match="no such"):
        load_result(tmp_path / "none.nc")


def test_rescoring_with_the_same_tolerances_changes_nothing(tiny_result):
    """Re-scoring from the stored contact values reproduces the run's verdicts exactly."""
    from envelope.results import rescore

    ds = load_result(tiny_result)
    again = rescore(ds, {})
    for v in ("trial_outcome", "trial_failed_mask", "success_rate", "failures"):
        np.testing.assert_array_equal(again[v].values, ds[v].values, err_msg=v)
    assert again.attrs["rescored_from_sha256"] == ds.attrs["config_sha256"]


def test_rescoring_with_looser_tolerances_only_adds_successes(tiny_result):
    """Looser speed and roll tolerances turn failed contacts into successes, never the
    reverse, and the new file stores the new tolerances."""
    from envelope.results import rescore

    ds = load_result(tiny_result)
    loose = rescore(ds, {"speed_m_s": 5.0, "roll_rad": 1.0, "roll_rate_rad_s": 5.0,
                         "yaw_err_rad": 1.0, "yaw_rate_rad_s": 5.0, "vel_direction_rad": 3.1})
    assert (loose["successes"] >= ds["successes"]).all()
    contact = ds["trial_contact"].sel(quantity="legs_zone").values == 1.0
    assert (loose["trial_outcome"].values[contact] == 0).all()
    assert study_of(loose).tolerances.speed_m_s == 5.0


def test_best_gains_ties_within_one_cell_go_to_the_fastest():
    """A pair whose zone is one grid cell larger (noise at 10 trials) does not beat a much
    faster pair; a pair two cells behind does not join the tie."""
    import xarray as xr

    from envelope.results import best_gains

    y0, z0 = np.round(np.arange(-0.2, 0.21, 0.1), 2), np.array([1.5, 1.6])   # cell 0.01 m²
    area = np.array([[0.10, 0.09], [0.08, 0.05]])                            # (kp, kd)
    time_s = np.array([[2.7, 1.7], [1.0, 0.5]])
    ds = xr.Dataset(
        {"zone_area_m2": (("strategy", "wind", "kp", "kd"), area[None, None]),
         "zone_align_time_s": (("strategy", "wind", "kp", "kd"), time_s[None, None])},
        coords={"y0": y0, "z0": z0, "kp": [1.0, 2.0], "kd": [0.1, 0.2],
                "strategy": ["TSLS"], "wind": [10.0]})
    assert best_gains(ds) == [(0, 1), (0, 0), (1, 0), (1, 1)]
