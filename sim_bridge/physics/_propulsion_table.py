"""Thrust-stand tables for ``propulsion``: CSV I/O, gridding and the interpolation kernel.

The CSV format (DESIGN.md "The dynamics model") and the hub-frame / angle-of-attack
conventions are documented in ``sim_bridge.physics.propulsion``; this module only moves
numbers. Loads are stored on the last axis of the grid in the order of ``LOAD_COLUMNS``.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.interpolate import griddata
from scipy.spatial import KDTree, QhullError

from sim_bridge.physics._jit import jit
from sim_bridge.physics.errors import ParameterError
from sim_bridge.physics.geometry import PWM_MAX_US, PWM_MIN_US

INPUT_COLUMNS = ("upper_cmd_us", "lower_cmd_us", "airspeed_m_s", "aoa_deg")
"""The four table axes, in grid order."""

REQUIRED_LOAD_COLUMNS = ("thrust_n", "torque_z_nm", "moment_x_nm", "moment_y_nm")
"""Measured loads every row must carry (DESIGN.md)."""

LOAD_COLUMNS = ("thrust_n", "h_force_n", "moment_x_nm", "moment_y_nm", "torque_z_nm")
"""Order of the loads on the last grid axis; ``h_force_n`` is optional in a CSV (default 0)."""

CSV_COLUMNS = INPUT_COLUMNS + REQUIRED_LOAD_COLUMNS + ("h_force_n",)
"""Column order written by ``write_rows``."""

MAX_AXIS_POINTS = 12
"""An axis inferred from a column with more distinct values than this is resampled."""

RESAMPLED_AXIS_POINTS = 6
"""Points of an axis resampled over the data range (pass ``axes`` to choose your own)."""


@dataclass(frozen=True)
class TableFitReport:
    """How a set of thrust-stand rows was put onto the regular grid.

    ``max_extrapolation_distance`` is the largest distance from an extrapolated grid node to
    the nearest measured point, in axis spans (each axis scaled to [0, 1]); 0 when nothing
    is extrapolated. Residuals compare the gridded table, interpolated back at every
    measured point, with the measurement.
    """

    n_rows: int
    grid_shape: tuple[int, int, int, int]
    n_measured_nodes: int
    n_interpolated_nodes: int
    n_extrapolated_nodes: int
    extrapolated_fraction: float
    max_extrapolation_distance: float
    rms_thrust_residual_n: float
    max_thrust_residual_n: float

    def __str__(self) -> str:
        return (f"{self.n_rows} rows onto grid {self.grid_shape}: "
                f"{self.n_measured_nodes} nodes measured, {self.n_interpolated_nodes} "
                f"interpolated, {self.n_extrapolated_nodes} extrapolated "
                f"({100.0 * self.extrapolated_fraction:.1f} %, up to "
                f"{self.max_extrapolation_distance:.3f} axis spans from data); thrust residual "
                f"rms {self.rms_thrust_residual_n:.3g} N, max {self.max_thrust_residual_n:.3g} N")


# ---- kernel --------------------------------------------------------------------------------


@jit
def _bracket_t(axis, x):
    """Lower index and weight of ``x`` on a strictly increasing axis, clamped at the ends."""
    n = axis.shape[0]
    if n == 1:
        return 0, 0.0
    if x < axis[0]:
        x = axis[0]
    elif x > axis[n - 1]:
        x = axis[n - 1]
    i = 0
    for k in range(1, n - 1):
        if x >= axis[k]:
            i = k
    return i, (x - axis[i]) / (axis[i + 1] - axis[i])


@jit
def _thrust_fraction_t(cmd_us, expo):
    a = (cmd_us - PWM_MIN_US) / (PWM_MAX_US - PWM_MIN_US)
    return (1.0 - expo) * a + expo * a * a


@jit
def _cmd_bracket_t(axis, cmd_us, expo):
    """As ``_bracket_t``, the weight taken linear in static thrust, (1 − e) a + e a², when
    the cell lies inside the PWM range (``expo < 0``: linear in µs)."""
    i, w = _bracket_t(axis, cmd_us)
    if axis.shape[0] > 1 and expo >= 0.0 and axis[i] >= PWM_MIN_US and axis[i + 1] <= PWM_MAX_US:
        c = axis[i] + w * (axis[i + 1] - axis[i])
        f0 = _thrust_fraction_t(axis[i], expo)
        df = _thrust_fraction_t(axis[i + 1], expo) - f0
        if df > 1e-12:
            w = (_thrust_fraction_t(c, expo) - f0) / df
    return i, w


@jit
def table_loads_t(ax_u, ax_l, ax_v, ax_a, loads, cmd_u, cmd_l, speed, aoa, expo):
    """Interpolate ``loads (n_u, n_l, n_v, n_a, 5)`` at one point; returns the 5 loads.

    Multilinear, with the two command weights taken in static-thrust fraction for thrust
    expo ``expo`` (exact for thrust ∝ Ω² at a fixed airspeed; ``expo < 0``: linear in µs).
    Inputs outside an axis are clamped to its end (no extrapolation at run time).
    """
    i, wi = _cmd_bracket_t(ax_u, cmd_u, expo)
    j, wj = _cmd_bracket_t(ax_l, cmd_l, expo)
    k, wk = _bracket_t(ax_v, speed)
    m, wm = _bracket_t(ax_a, aoa)
    n_u, n_l, n_v, n_a = ax_u.shape[0], ax_l.shape[0], ax_v.shape[0], ax_a.shape[0]
    r0 = r1 = r2 = r3 = r4 = 0.0
    for c in range(16):
        w = 1.0
        ii, jj, kk, mm = i, j, k, m
        if c & 1:
            w *= wi
            ii = min(i + 1, n_u - 1)
        else:
            w *= 1.0 - wi
        if c & 2:
            w *= wj
            jj = min(j + 1, n_l - 1)
        else:
            w *= 1.0 - wj
        if c & 4:
            w *= wk
            kk = min(k + 1, n_v - 1)
        else:
            w *= 1.0 - wk
        if c & 8:
            w *= wm
            mm = min(m + 1, n_a - 1)
        else:
            w *= 1.0 - wm
        r0 += w * loads[ii, jj, kk, mm, 0]
        r1 += w * loads[ii, jj, kk, mm, 1]
        r2 += w * loads[ii, jj, kk, mm, 2]
        r3 += w * loads[ii, jj, kk, mm, 3]
        r4 += w * loads[ii, jj, kk, mm, 4]
    return r0, r1, r2, r3, r4


# ---- CSV -------------------------------------------------------------------------------------


def read_rows(path: str | Path) -> tuple[np.ndarray, np.ndarray, dict[str, str]]:
    """Read a thrust-stand CSV: ``(inputs (N, 4), loads (N, 5), header metadata)``.

    Lines starting with ``#`` are comments; ``# key: value`` comments (key an identifier,
    e.g. ``# spin_upper: -1``) become metadata.
    Raises ParameterError naming the file and line of a missing column, a non-numeric or
    NaN value, a negative command or airspeed, or an angle of attack outside [-90, 90] deg.
    """
    path = Path(path)
    meta: dict[str, str] = {}
    lines: list[tuple[int, str]] = []
    with path.open(newline="") as fh:
        for line_no, line in enumerate(fh, start=1):
            text = line.strip()
            if text.startswith("#"):
                key, sep, value = text[1:].partition(":")
                if sep and key.strip().isidentifier():
                    meta[key.strip()] = value.strip()
            elif text:
                lines.append((line_no, line))
    if not lines:
        raise ParameterError(f"{path}: no header row and no data")
    reader = csv.reader([ln for _, ln in lines])
    header = [h.strip() for h in next(reader)]
    missing = [c for c in INPUT_COLUMNS + REQUIRED_LOAD_COLUMNS if c not in header]
    if missing:
        raise ParameterError(f"{path}: missing column(s) {', '.join(missing)}")
    col = {name: header.index(name) for name in header}
    inputs, loads = [], []
    for (line_no, _), fields in zip(lines[1:], reader, strict=True):
        where = f"{path}: line {line_no}"
        if len(fields) != len(header):
            raise ParameterError(f"{where}: {len(fields)} fields, header has {len(header)}")
        row = {}
        for name in header:
            try:
                row[name] = float(fields[col[name]])
            except ValueError as exc:
                raise ParameterError(f"{where}: {name} is not a number: {fields[col[name]]!r}"
                                     ) from exc
            if not math.isfinite(row[name]):
                raise ParameterError(f"{where}: {name} must be finite, got {row[name]!r}")
        for name in ("upper_cmd_us", "lower_cmd_us", "airspeed_m_s"):
            if row[name] < 0.0:
                raise ParameterError(f"{where}: {name} must be >= 0, got {row[name]!r}")
        if not -90.0 <= row["aoa_deg"] <= 90.0:
            raise ParameterError(f"{where}: aoa_deg must be within [-90, 90], got "
                                 f"{row['aoa_deg']!r}")
        inputs.append([row[c] for c in INPUT_COLUMNS])
        loads.append([row.get(c, 0.0) for c in LOAD_COLUMNS])
    if not inputs:
        raise ParameterError(f"{path}: header but no data rows")
    return np.array(inputs), np.array(loads), meta


def write_rows(path: str | Path, inputs: np.ndarray, loads: np.ndarray,
               comments: Sequence[str] = ()) -> Path:
    """Write rows in the CSV format read by ``read_rows`` (``# ``-prefixed comments first)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        for c in comments:
            fh.write(f"# {c}\n")
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(CSV_COLUMNS)
        order = [LOAD_COLUMNS.index(c) for c in CSV_COLUMNS[4:]]
        for x, y in zip(inputs, loads, strict=True):
            w.writerow([f"{v:.10g}" for v in (*x, *y[order])])
    return path


# ---- gridding --------------------------------------------------------------------------------


def _infer_axis(values: np.ndarray) -> np.ndarray:
    u = np.unique(np.round(values, 9))
    if u.size <= MAX_AXIS_POINTS:
        return u
    return np.linspace(u[0], u[-1], RESAMPLED_AXIS_POINTS)


def grid_rows(inputs: np.ndarray, loads: np.ndarray,
              axes: Sequence[Sequence[float]] | None = None, expo: float = -1.0
              ) -> tuple[tuple[np.ndarray, ...], np.ndarray, TableFitReport]:
    """Put scattered rows onto a regular grid: ``(axes, grid (n_u, n_l, n_v, n_a, 5), report)``.

    Axes default to the distinct values of each column (resampled when there are more than
    ``MAX_AXIS_POINTS``). Rows at zero airspeed apply to every angle of attack. A node with
    rows on it takes their mean; any other node inside the convex hull of the data is
    interpolated linearly (scipy ``griddata``, axes scaled to [0, 1]); nodes outside it take
    the nearest row and are counted as extrapolated in the report. ``expo`` is the thrust
    expo used by ``table_loads_t`` when the residuals are computed.
    """
    x = np.asarray(inputs, dtype=np.float64)
    y = np.asarray(loads, dtype=np.float64)
    n_rows = x.shape[0]
    if axes is None:
        ax = tuple(_infer_axis(x[:, d]) for d in range(4))
    else:
        ax = tuple(np.array(a, dtype=np.float64) for a in axes)
    for name, a in zip(INPUT_COLUMNS, ax, strict=True):
        if a.ndim != 1 or a.size < 1 or not np.all(np.isfinite(a)) or np.any(np.diff(a) <= 0):
            raise ParameterError(f"table axis {name} must be finite and strictly increasing, "
                                 f"got {a!r}")
    # zero airspeed: the angle of attack is undefined, the row holds for all of them
    still = x[:, 2] <= 1e-9
    if np.any(still):
        xs = np.repeat(x[still], ax[3].size, axis=0)
        xs[:, 3] = np.tile(ax[3], int(still.sum()))
        x = np.concatenate([x[~still], xs])
        y = np.concatenate([y[~still], np.repeat(y[still], ax[3].size, axis=0)])
    shape = tuple(a.size for a in ax)
    lo = np.array([a[0] for a in ax])
    span = np.array([a[-1] - a[0] for a in ax])
    scale = np.where(span > 0.0, span, 1.0)
    total = np.zeros((*shape, 5))
    count = np.zeros(shape)
    idx = np.empty((x.shape[0], 4), dtype=np.int64)
    on_node = np.ones(x.shape[0], dtype=bool)
    for d, a in enumerate(ax):
        k = np.clip(np.searchsorted(a, x[:, d]), 0, a.size - 1)
        km = np.clip(k - 1, 0, a.size - 1)
        k = np.where(np.abs(a[km] - x[:, d]) < np.abs(a[k] - x[:, d]), km, k)
        idx[:, d] = k
        on_node &= np.abs(a[k] - x[:, d]) <= 1e-6 * scale[d]
    for i in np.flatnonzero(on_node):
        total[tuple(idx[i])] += y[i]
        count[tuple(idx[i])] += 1.0
    grid = np.where(count[..., None] > 0, total / np.maximum(count, 1.0)[..., None], np.nan)
    missing = count == 0
    n_extra, max_dist = 0, 0.0
    if np.any(missing):
        nodes = np.stack(np.meshgrid(*ax, indexing="ij"), axis=-1)[missing]
        dims = span > 0.0
        pts = ((x - lo) / scale)[:, dims]
        q = ((nodes - lo) / scale)[:, dims]
        try:
            fill = griddata(pts, y, q, method="linear")
        except (QhullError, ValueError):
            fill = np.full((q.shape[0], 5), np.nan)
        outside = np.any(np.isnan(fill), axis=1)
        if np.any(outside):
            dist, near = KDTree(pts).query(q[outside])
            fill[outside] = y[near]
            n_extra, max_dist = int(outside.sum()), float(np.max(dist))
        grid[missing] = fill
    grid = np.ascontiguousarray(grid)
    resid = np.array([
        table_loads_t(*ax, grid, *xi, expo)[0] for xi in np.asarray(inputs, dtype=np.float64)
    ]) - np.asarray(loads)[:, 0]
    n_nodes = int(np.prod(shape))
    report = TableFitReport(
        n_rows=n_rows, grid_shape=shape,  # type: ignore[arg-type]
        n_measured_nodes=int(np.sum(~missing)),
        n_interpolated_nodes=int(np.sum(missing)) - n_extra,
        n_extrapolated_nodes=n_extra, extrapolated_fraction=n_extra / n_nodes,
        max_extrapolation_distance=max_dist,
        rms_thrust_residual_n=float(np.sqrt(np.mean(resid ** 2))),
        max_thrust_residual_n=float(np.max(np.abs(resid))),
    )
    return ax, grid, report
