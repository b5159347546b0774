"""LiDAR cable-pose sensor: what the perception stack publishes on MQTT (DESIGN.md).

Model
-----
* **Scans** happen every ``1 / rate_hz`` s. Trajectory i scans at
  ``t0_s + φ_i + k / rate_hz`` (k = 0, 1, …; φ_i uniform in one period, drawn from its
  Generator, when ``random_phase``; else 0). The caller steps the model with the
  simulation time; a scan is taken at the first call with ``t_s`` at or past its
  scheduled time, sampling the truth passed to that call, and is stamped with that
  ``t_s`` (so ``stamp`` is exactly the time of the pose it carries; with a 400 Hz caller
  the scan instants jitter by < 2.5 ms). ``seq`` counts scans from 0, dropped ones
  included, so a dropout shows as a gap in ``seq``. Calls must come at least once per
  scan period; scheduled scans that fall between two calls are skipped (their ``seq``
  is used up).
* **Truth**: ``cable.conductor_poses_body`` — the pierce point (y, z) of each conductor
  through the body y–z plane at the CoM and its yaw from body x (the sensor is at the CoM).
* **Field of view**: a conductor is reported only if its truth pose is defined (within the
  span), its range ``ρ = √(y² + z²)`` is within [``min_range_m``, ``max_range_m``], its
  cross-track angle ``|atan2(y, z)|`` (0 straight down) is within
  ``fov_cross_half_angle_rad`` and ``|yaw|`` within ``fov_yaw_half_angle_rad``.
* **Noise**: independent Gaussian on y, z, yaw per scan and conductor, standard deviations
  ``noise_*`` × (1 + ``noise_growth_per_m`` ρ); the noisy yaw is re-wrapped to
  (−π/2, π/2].
* **Quality** (0–1): ``clip(quality_max − quality_drop_per_m ρ, 0, 1)``, deterministic.
* **Dropout**: with probability ``dropout_probability`` a whole scan is lost (no message).
  A scan that sees no conductor is still delivered, with an empty ``cables`` list.
* **Latency**: a scan is delivered at the first call with
  ``t_s ≥ stamp + latency_s + U(0, latency_jitter_s)``; ``latency_jitter_s`` is below one
  period, so scans arrive in order. Should several become due in one call (coarse
  stepping), only the newest is returned.

Randomness: one ``np.random.Generator`` per trajectory, consumed in a fixed order (the
phase ``uniform(0, period)`` when ``random_phase``, then one ``standard_normal((B, 3M + 2))``
per block of ``B = block_scans`` scans: per scan the y, z, yaw normals of each conductor,
then ξ_d (the scan is dropped when ξ_d < Φ⁻¹(p)) and ξ_j (jitter = Φ(ξ_j) ×
``latency_jitter_s``)), so results do not depend on the batch size. One Generator call per
block keeps the per-scan cost low for 10⁵ trajectories.

No clock, no I/O: ``mqtt_payload`` builds the DESIGN.md message dict; publishing it is the
shell's job.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any, NamedTuple

import numpy as np
from scipy import special

from sim_bridge.physics import _validate
from sim_bridge.physics.cable import CableParams, conductor_poses_body
from sim_bridge.physics.errors import ParameterError

SCHEMA_VERSION = 1
"""``v`` of the cable-pose MQTT message (DESIGN.md)."""

MIN_RATE_HZ = 10.0
MAX_RATE_HZ = 20.0
"""Scan-rate bounds of the cable-pose interface (DESIGN.md: 10–20 Hz)."""


class _LidarParamsFields(NamedTuple):
    rate_hz: float = 15.0
    latency_s: float = 0.05
    latency_jitter_s: float = 0.0
    noise_y_m: float = 0.02
    noise_z_m: float = 0.02
    noise_yaw_rad: float = 0.01
    noise_growth_per_m: float = 0.0
    dropout_probability: float = 0.02
    fov_cross_half_angle_rad: float = math.radians(60.0)
    fov_yaw_half_angle_rad: float = math.radians(60.0)
    min_range_m: float = 0.1
    max_range_m: float = 15.0
    quality_max: float = 0.95
    quality_drop_per_m: float = 0.02
    random_phase: bool = True


class LidarParams(_LidarParamsFields):
    """Cable-pose sensor parameters (estimates for a scanning LiDAR + line fit).

    * ``rate_hz`` — scan rate, Hz, in [10, 20] (DESIGN.md). Default 15.
    * ``latency_s`` — scan-to-delivery delay, s, in [0, 1]. Default 0.05.
    * ``latency_jitter_s`` — extra uniform delay U(0, jitter), s, in [0, 1/rate_hz).
      Default 0.
    * ``noise_y_m``, ``noise_z_m`` — 1σ noise on y and z, m, ≥ 0. Default 0.02 each.
    * ``noise_yaw_rad`` — 1σ noise on yaw, rad, ≥ 0. Default 0.01.
    * ``noise_growth_per_m`` — relative noise growth with range, 1/m, ≥ 0: σ(ρ) =
      σ (1 + g ρ). Default 0 (constant).
    * ``dropout_probability`` — probability that a scan is lost, in [0, 1]. Default 0.02.
    * ``fov_cross_half_angle_rad`` — half-angle of the field of view across track in the
      body y–z plane, from straight down, rad, in (0, π]. Default 60° (the study's worst
      start, 1.5 m aside at 1.5 m above, is at 45°).
    * ``fov_yaw_half_angle_rad`` — largest |yaw| of a conductor still detected, rad, in
      (0, π/2]. Default 60°.
    * ``min_range_m``, ``max_range_m`` — range window, m, 0 ≤ min < max. Defaults 0.1, 15
      (a seated drone, 0.2 m above the cable, still sees it).
    * ``quality_max`` — quality at zero range, in [0, 1]. Default 0.95.
    * ``quality_drop_per_m`` — quality lost per metre of range, 1/m, ≥ 0. Default 0.02.
    * ``random_phase`` — draw each trajectory's scan phase (True) or scan at t0 (False).
    """

    __slots__ = ()

    def __new__(cls, *args: Any, **kwargs: Any) -> LidarParams:
        self = super().__new__(cls, *args, **kwargs)
        rate = _validate.in_range("rate_hz", self.rate_hz, MIN_RATE_HZ, MAX_RATE_HZ)
        jitter = _validate.non_negative("latency_jitter_s", self.latency_jitter_s)
        if jitter >= 1.0 / rate:
            raise ParameterError(f"latency_jitter_s ({jitter}) must be below one scan period "
                                 f"({1.0 / rate} s) so scans stay in order")
        lo = _validate.non_negative("min_range_m", self.min_range_m)
        hi = _validate.positive("max_range_m", self.max_range_m)
        if not lo < hi:
            raise ParameterError(f"min_range_m ({lo}) must be below max_range_m ({hi})")
        fov_cross = _validate.positive("fov_cross_half_angle_rad", self.fov_cross_half_angle_rad)
        fov_yaw = _validate.positive("fov_yaw_half_angle_rad", self.fov_yaw_half_angle_rad)
        if not isinstance(self.random_phase, bool | np.bool_):
            raise ParameterError(f"random_phase must be a bool, got {self.random_phase!r}")
        return super().__new__(
            cls,
            rate,
            _validate.in_range("latency_s", self.latency_s, 0.0, 1.0),
            jitter,
            _validate.non_negative("noise_y_m", self.noise_y_m),
            _validate.non_negative("noise_z_m", self.noise_z_m),
            _validate.non_negative("noise_yaw_rad", self.noise_yaw_rad),
            _validate.non_negative("noise_growth_per_m", self.noise_growth_per_m),
            _validate.in_range("dropout_probability", self.dropout_probability, 0.0, 1.0),
            _validate.in_range("fov_cross_half_angle_rad", fov_cross, 0.0, math.pi),
            _validate.in_range("fov_yaw_half_angle_rad", fov_yaw, 0.0, 0.5 * math.pi),
            lo,
            hi,
            _validate.in_range("quality_max", self.quality_max, 0.0, 1.0),
            _validate.non_negative("quality_drop_per_m", self.quality_drop_per_m),
            bool(self.random_phase),
        )

    # so that _replace validates too; mypy's synthesized NamedTuple._make admits no override
    @classmethod
    def _make(cls, iterable: Iterable[Any]) -> LidarParams:  # type: ignore[override]
        return cls(*iterable)

    @property
    def period_s(self) -> float:
        """Scan period 1 / rate_hz, s."""
        return 1.0 / self.rate_hz


class LidarScans(NamedTuple):
    """Scans delivered by one ``LidarModel.step`` call, batch-first (N trajectories, M
    conductors). Entries of trajectories without a delivery are NaN / −1 / False.

    * ``delivered`` (N,) bool — a scan reached the subscriber at this call.
    * ``stamp_s`` (N,) — sensor time of the scan (the truth it carries), s.
    * ``seq`` (N,) int64 — scan counter.
    * ``valid`` (N, M) bool — conductor j is in the scan (in view).
    * ``y_m``, ``z_m`` (N, M) — pierce point, body FRD, m; ``yaw_rad`` (N, M) — conductor
      yaw from body x, (−π/2, π/2]; ``quality`` (N, M) in [0, 1].
    * ``conductor_ids`` (M,) int64 — the MQTT ``id`` of each conductor column.
    """

    delivered: np.ndarray
    stamp_s: np.ndarray
    seq: np.ndarray
    valid: np.ndarray
    y_m: np.ndarray
    z_m: np.ndarray
    yaw_rad: np.ndarray
    quality: np.ndarray
    conductor_ids: np.ndarray


def _wrap_half_pi(a: np.ndarray) -> np.ndarray:
    """Wrap line angles to (−π/2, π/2]."""
    return math.pi / 2 - np.mod(math.pi / 2 - a, math.pi)


class LidarModel:
    """Batched cable-pose sensor (module docstring). Holds the scans in flight.

    ``LidarModel(params, cable, rngs, t0_s=0.0, block_scans=16)`` — one Generator per
    trajectory; ``step(t_s, pos_ned_m (N, 3), q_ned_frd (N, 4)) -> LidarScans``.
    """

    def __init__(self, params: LidarParams, cable: CableParams,
                 rngs: Sequence[np.random.Generator], t0_s: float = 0.0,
                 block_scans: int = 16) -> None:
        if not isinstance(params, LidarParams):
            raise ParameterError(f"params must be LidarParams, got {type(params).__name__}")
        if not isinstance(cable, CableParams):
            raise ParameterError(f"cable must be CableParams, got {type(cable).__name__}")
        rngs = list(rngs)
        if not rngs or not all(isinstance(g, np.random.Generator) for g in rngs):
            raise ParameterError("rngs must be a non-empty sequence of np.random.Generator")
        if int(block_scans) < 1:
            raise ParameterError(f"block_scans must be >= 1, got {block_scans!r}")
        self.params = params
        self.cable = cable
        self._rngs = rngs
        n = len(rngs)
        m = cable.conductor_offsets_m.shape[0]
        period = params.period_s
        phase = np.array([g.uniform(0.0, period) for g in rngs]) if params.random_phase \
            else np.zeros(n)
        self._base_s = _validate.finite("t0_s", t0_s) + phase
        self._next_seq = np.zeros(n, dtype=np.int64)
        depth = math.ceil((params.latency_s + params.latency_jitter_s) * params.rate_hz) + 2
        self._due_s = np.full((n, depth), np.inf)
        self._first_due_s = np.full(n, np.inf)  # min of _due_s per row
        self._next_scan_s = self._base_s.copy()  # base + next_seq · period
        self._stamp_s = np.full((n, depth), np.nan)
        self._seq = np.full((n, depth), -1, dtype=np.int64)
        self._meas = np.full((n, depth, m, 4), np.nan)  # y, z, yaw, quality
        self._valid = np.zeros((n, depth, m), dtype=bool)
        self._block = int(block_scans)
        self._noise = np.empty((n, self._block, 3 * m + 2))  # y, z, yaw per conductor; drop; jitter
        self._drop_below = float(special.ndtri(params.dropout_probability))
        self._cursor = np.full(n, self._block, dtype=np.int64)

    @property
    def n(self) -> int:
        """Number of trajectories."""
        return len(self._rngs)

    @property
    def scans_taken(self) -> np.ndarray:
        """(N,) int64 scans taken so far per trajectory (= the next ``seq``; dropped and
        skipped scans included)."""
        return self._next_seq.copy()

    @property
    def next_scan_s(self) -> np.ndarray:
        """(N,) scheduled time of each trajectory's next scan, s."""
        return self._next_scan_s.copy()

    def _refill(self, rows: np.ndarray) -> None:
        shape = self._noise.shape[1:]
        for i in rows[self._cursor[rows] >= self._block]:
            self._noise[i] = self._rngs[i].standard_normal(shape)
            self._cursor[i] = 0

    def _scan(self, t_s: float, rows: np.ndarray, pos: np.ndarray, quat: np.ndarray) -> None:
        P = self.params
        self._refill(rows)
        c = self._cursor[rows]
        self._cursor[rows] += 1
        drawn = self._noise[rows, c]  # (K, 3M + 2)
        noise = drawn[:, :-2].reshape(rows.size, -1, 3)  # (K, M, 3)
        kept = ~(drawn[:, -2] < self._drop_below)  # P(z < Φ⁻¹(p)) = p
        due = t_s + P.latency_s + special.ndtr(drawn[:, -1]) * P.latency_jitter_s
        truth = conductor_poses_body(self.cable, pos[rows], quat[rows])
        y, z, yaw = truth[..., 0], truth[..., 1], truth[..., 2]
        with np.errstate(invalid="ignore"):
            rng_m = np.hypot(y, z)
            visible = (np.isfinite(rng_m) & (rng_m >= P.min_range_m) & (rng_m <= P.max_range_m)
                       & (np.abs(np.arctan2(y, z)) <= P.fov_cross_half_angle_rad)
                       & (np.abs(yaw) <= P.fov_yaw_half_angle_rad))
        scale = 1.0 + P.noise_growth_per_m * np.where(visible, rng_m, 0.0)
        meas = np.stack([
            y + P.noise_y_m * scale * noise[..., 0],
            z + P.noise_z_m * scale * noise[..., 1],
            _wrap_half_pi(yaw + P.noise_yaw_rad * scale * noise[..., 2]),
            np.clip(P.quality_max - P.quality_drop_per_m * rng_m, 0.0, 1.0),
        ], axis=-1)
        meas[~visible] = np.nan
        seq = self._next_seq[rows]
        slot = seq % self._due_s.shape[1]
        keep_rows, keep_slot = rows[kept], slot[kept]
        self._due_s[keep_rows, keep_slot] = due[kept]
        self._first_due_s[keep_rows] = np.minimum(self._first_due_s[keep_rows], due[kept])
        self._stamp_s[keep_rows, keep_slot] = t_s
        self._seq[keep_rows, keep_slot] = seq[kept]
        self._meas[keep_rows, keep_slot] = meas[kept]
        self._valid[keep_rows, keep_slot] = visible[kept]
        # next scheduled scan strictly after t_s (skipped slots use up their seq)
        behind = np.floor((t_s - self._next_scan_s[rows]) * P.rate_hz).astype(np.int64)
        self._next_seq[rows] += np.maximum(behind, 0) + 1
        self._next_scan_s[rows] = self._base_s[rows] + self._next_seq[rows] * P.period_s

    def step(self, t_s: float, pos_ned_m: np.ndarray, q_ned_frd: np.ndarray) -> LidarScans:
        """Advance to simulation time ``t_s`` with the truth pose (N, 3), (N, 4) at ``t_s``;
        return the scans delivered at this call."""
        t_s = _validate.finite("t_s", t_s)
        n = self.n
        pos = np.asarray(pos_ned_m, dtype=np.float64).reshape(-1, 3)
        quat = np.asarray(q_ned_frd, dtype=np.float64).reshape(-1, 4)
        if pos.shape[0] != n or quat.shape[0] != n:
            raise ValueError(f"expected {n} poses, got {pos.shape[0]} positions and "
                             f"{quat.shape[0]} attitudes")
        rows = np.flatnonzero(t_s >= self._next_scan_s)
        if rows.size:
            self._scan(t_s, rows, pos, quat)
        m = self._meas.shape[2]
        out = LidarScans(
            delivered=np.zeros(n, dtype=bool),
            stamp_s=np.full(n, np.nan),
            seq=np.full(n, -1, dtype=np.int64),
            valid=np.zeros((n, m), dtype=bool),
            y_m=np.full((n, m), np.nan),
            z_m=np.full((n, m), np.nan),
            yaw_rad=np.full((n, m), np.nan),
            quality=np.full((n, m), np.nan),
            conductor_ids=self.cable.conductor_ids,
        )
        cand = np.flatnonzero(self._first_due_s <= t_s)
        if cand.size:
            due_s = self._due_s[cand]
            due = due_s <= t_s
            has = due.any(axis=1)
            got = cand[has]
            slot = np.argmax(np.where(due[has], self._stamp_s[got], -np.inf), axis=1)
            out.delivered[got] = True
            out.stamp_s[got] = self._stamp_s[got, slot]
            out.seq[got] = self._seq[got, slot]
            out.valid[got] = self._valid[got, slot]
            meas = self._meas[got, slot]
            out.y_m[got] = meas[..., 0]
            out.z_m[got] = meas[..., 1]
            out.yaw_rad[got] = meas[..., 2]
            out.quality[got] = meas[..., 3]
            due_s[due] = np.inf
            self._due_s[cand] = due_s
            self._first_due_s[cand] = due_s.min(axis=1)
        return out


def mqtt_payload(scans: LidarScans, i: int = 0) -> dict[str, Any] | None:
    """Trajectory ``i``'s delivered scan as the DESIGN.md cable-pose message dict, or None.

    ``{"v": 1, "stamp": s, "seq": int, "cables": [{"id", "y", "z", "yaw", "quality"}…]}``
    with plain Python ints and floats (``json.dumps(..., allow_nan=False)`` accepts it).
    """
    if not bool(scans.delivered[i]):
        return None
    cables = [
        {"id": int(scans.conductor_ids[j]), "y": float(scans.y_m[i, j]),
         "z": float(scans.z_m[i, j]), "yaw": float(scans.yaw_rad[i, j]),
         "quality": float(scans.quality[i, j])}
        for j in range(scans.valid.shape[1]) if scans.valid[i, j]
    ]
    return {"v": SCHEMA_VERSION, "stamp": float(scans.stamp_s[i]), "seq": int(scans.seq[i]),
            "cables": cables}
