"""Study files: validation before any work, axes, overrides, presets."""

from __future__ import annotations

from pathlib import Path

import pytest

from envelope.errors import StudyError
from envelope.presets import preset, preset_names
from envelope.study import apply_overrides, load_study, parse_axis, study_from_mapping
from tests.envelope.conftest import TINY


def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_axis_forms_agree():
    """A range, its string form and the explicit list give the same axis (stop kept)."""
    assert parse_axis("-1.5:1.5:0.1") == parse_axis({"start": -1.5, "stop": 1.5, "step": 0.1})
    assert len(parse_axis("-1.5:1.5:0.1")) == 31
    assert parse_axis({"start": 1.5, "stop": 2.5, "num": 11})[-1] == 2.5
    assert parse_axis("5,10") == (5.0, 10.0) == parse_axis([10, 5])
    assert parse_axis(3) == (3.0,)


def test_design_gains_grid_is_ten_by_thirty():
    """Kp 0.1…5 step 0.5 and Kd 0.01…3 step 0.1 are the 300 pairs of DESIGN.md."""
    kp = parse_axis("0.1:5:0.5")
    kd = parse_axis("0.01:3:0.1")
    assert (len(kp), len(kd)) == (10, 30)
    assert kp[-1] == pytest.approx(4.6)
    assert kd[-1] == pytest.approx(2.91)


def test_yaml_and_toml_load_the_same_study(tmp_path):
    """The same keys in YAML and TOML give equal studies."""
    y = _write(tmp_path, "s.yaml", "name: s\ntrials: 3\nstrategies: [DLS]\n"
                                   "grid: {y0_m: '-1:1:0.5', z0_m: [2.0]}\n"
                                   "wind: {mean_km_h: [5, 10]}\n")
    t = _write(tmp_path, "s.toml", 'name = "s"\ntrials = 3\nstrategies = ["DLS"]\n'
                                   '[grid]\ny0_m = "-1:1:0.5"\nz0_m = [2.0]\n'
                                   '[wind]\nmean_km_h = [5, 10]\n')
    a, b = load_study(y), load_study(t)
    assert a == b
    assert a.shape == (1, 2, 1, 5)
    assert a.n_trajectories == 30


@pytest.mark.parametrize(("text", "needle"), [
    ("trials: 3\ncolour: red\n", "colour: unknown key"),
    ("grid: {y0_m: [0.0], z0_m: [2.0], x0_m: [1]}\n", "grid.x0_m: unknown key"),
    ("trials: -2\n", "trials"),
    ("trials: 0\n", "trials"),
    ("grid: {y0_m: [], z0_m: [2.0]}\n", "grid.y0_m"),
    ("grid: {y0_m: '1:0:0.1', z0_m: [2.0]}\n", "grid.y0_m"),
    ("wind: {mean_km_h: [-5, 10]}\n", "wind.mean_km_h"),
    ("wind: {mean_km_h: [5], sigma_km_h: -1}\n", "wind.sigma_km_h"),
    ("grid: {y0_m: [0.0], z0_m: [0.0, 1.0]}\n", "grid.z0_m"),
    ("strategies: [DLS, XLS]\n", "strategies"),
    ("strategies: []\n", "strategies"),
    ("gains: {kp_y: [-1]}\n", "gains"),
    ("control: {hlpc: {kp_y_1_s: -1}}\n", "control"),
    ("lidar: {rate_hz: 100}\n", "lidar"),
    ("entry: descend\nstrategies: [DLS]\n", "descend"),
])
def test_bad_study_files_fail_with_the_field_named(tmp_path, text, needle):
    """Unknown keys, bad trials, empty grids, negative winds ... raise StudyError naming
    the field."""
    with pytest.raises(StudyError) as info:
        load_study(_write(tmp_path, "bad.yaml", text))
    assert needle in str(info.value)
    assert "bad.yaml" in str(info.value)


def test_unparseable_and_unknown_suffix_are_study_errors(tmp_path):
    """Broken YAML, a list at the top and a .json file are reported, not raised raw."""
    for name, text in (("a.yaml", "trials: [1,\n"), ("b.yaml", "- 1\n"), ("c.json", "{}")):
        with pytest.raises(StudyError):
            load_study(_write(tmp_path, name, text))
    with pytest.raises(StudyError, match="cannot read"):
        load_study(tmp_path / "missing.yaml")


def test_overrides_are_validated_again():
    """Dotted overrides replace fields and go through the same validation."""
    st = study_from_mapping(TINY)
    st2 = apply_overrides(st, {"wind.mean_km_h": "5,15", "trials": 4})
    assert st2.wind.mean_km_h == (5.0, 15.0)
    assert st2.trials == 4
    with pytest.raises(StudyError, match=r"wind\.mean_km_h"):
        apply_overrides(st, {"wind.mean_km_h": [-1]})


def test_canonical_json_round_trips_and_hashes_stably():
    """The stored JSON rebuilds the same study; the hash ignores key order."""
    st = study_from_mapping(TINY)
    again = study_from_mapping(dict(reversed(list(TINY.items()))))
    assert again.config_hash() == st.config_hash()
    import json

    assert study_from_mapping(json.loads(st.canonical_json())) == st


def test_presets_have_the_design_resolution():
    """Every preset validates; paper = the four studies at 31 x 11 x 10 and 300 gain pairs."""
    assert set(preset_names()) >= {"wind-maps", "gains", "strategies", "merged-zone", "paper"}
    paper = preset("paper")
    assert [s.name for s in paper] == ["wind-maps", "strategies", "merged-zone", "gains"]
    for s in paper:
        assert s.shape[-2:] == (11, 31)
        assert s.trials == 10
    gains = paper[-1]
    assert gains.objective == "align"
    assert gains.shape == (1, 1, 10, 30, 11, 31)
    assert gains.n_trajectories == 1_023_000
    assert paper[0].wind.mean_km_h == (5.0, 10.0, 15.0, 20.0)
    with pytest.raises(StudyError, match="unknown preset"):
        preset("nope")
