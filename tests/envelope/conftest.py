"""Shared fixtures of the envelope tests: tiny studies and their in-process results."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("numba")
pytest.importorskip("xarray")

from envelope.study import Study, study_from_mapping

TINY = {
    "name": "tiny", "seed": 7, "trials": 2, "strategies": ["DLS", "TSLS"],
    "grid": {"y0_m": [-0.4, 0.0, 0.4], "z0_m": [1.5]},
    "wind": {"mean_km_h": [5.0]},
    "durations": {"trim_s": 2.0, "settle_s": 0.3, "max_s": 11.0},
}
"""Twelve short trajectories: both strategies from three states at one wind."""


def tiny_study(**changes: object) -> Study:
    """TINY with top-level keys replaced."""
    return study_from_mapping({**TINY, **changes}, "tiny test study")


@pytest.fixture(scope="session")
def tiny_result(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """TINY run in-process (chunk 4096) and written; the reference file of the suite."""
    from envelope.results import write_result
    from envelope.runner import RunOptions, run_study

    ds, _ = run_study(tiny_study(), RunOptions(progress=False))
    return write_result(ds, tmp_path_factory.mktemp("tiny") / "tiny.nc")


def synthetic_result(study: Study, success, *, trace: bool = True):
    """A result Dataset without simulation: trial k of a cell succeeds when
    ``success(strategy, wind_km_h, kp, kd, z0, y0, k)`` is true (failures get the SPEED
    check), with align times 1 s + |y0| and a decaying trace per map."""
    import numpy as np

    from envelope.engine import Outcome
    from envelope.results import TRIAL_FIELDS, build_dataset
    from envelope.runner import reference_cells

    shape = study.shape
    n = study.trials
    out = {name: np.zeros((study.n_cells, n), dtype=np.float64 if np.dtype(dt).kind == "f"
                          else dt) for name, dt in TRIAL_FIELDS.items()}
    kp = study.kp_axis or (None,)
    kd = study.kd_axis or (None,)
    for c in range(study.n_cells):
        idx = np.unravel_index(c, shape)
        g = (kp[idx[2]], kd[idx[3]]) if study.gains is not None else (None, None)
        s, w = study.strategies[idx[0]], study.wind.mean_km_h[idx[1]]
        z, y = study.grid.z0_m[idx[-2]], study.grid.y0_m[idx[-1]]
        for k in range(n):
            ok = bool(success(s, w, *g, z, y, k))
            out["outcome"][c, k] = int(Outcome.SUCCESS if ok else Outcome.FAILED)
            out["failed_mask"][c, k] = 0 if ok else 1 << 3
            out["align_time_s"][c, k] = 1.0 + abs(y)
            out["contact_time_s"][c, k] = 5.0 + z
            out["gate_time_s"][c, k] = np.nan
    traces = {}
    if trace:
        t = np.arange(1, 101) * 0.05
        refs = reference_cells(study)
        gains = np.linspace(0.5, 2.0, refs.size)[:, None]
        traces = {"time_s": t, "y_m": 1.5 * np.exp(-gains * t), "y0": study.grid.y0_m[-1],
                  "z0": study.grid.z0_m[len(study.grid.z0_m) // 2], "trial": 0}
    return build_dataset(study, out, traces, physics_steps=0)
