"""Von Kármán turbulence (MIL-F-8785C low-altitude model) plus a mean wind.

Conventions
-----------
* Wind is the **air velocity in NED** (the direction the air moves *to*), m/s.
  ``WindParams.from_deg`` is where the mean wind comes *from*, degrees clockwise from north
  (meteorological / ArduPilot ``SIM_WIND_DIR``): ``from_deg = 90`` (from the east) gives the
  mean wind vector ``(0, -U, 0)``.
* Turbulence axes (MIL-F-8785C low altitude, PHYSICS.md 1.1): ``u`` along the mean wind
  (unit vector pointing downwind), ``w`` vertical **down** (NED +z, the MIL ``w_g``
  sign), ``v = w × u`` horizontal, to the right looking downwind; ``(u, v, w)`` is a
  right-handed triad. ``WindFilter.axes_ned[:, :, c]`` is the NED unit vector of axis c.
  With zero mean wind the axes still follow ``from_deg``.
* Spectra use the **8785C** length convention (one-sided, integral = σ²):
  ``L_u = L_v = h / (0.177 + 0.000823 h)^1.2``, ``L_w = h`` (h in ft, clamped to ≥ 10 ft),
  spectra with ``a = Γ(1/3) / (√π Γ(5/6)) = 1.33899`` (``VK_A``).
* Intensities: ``sigma_m_s`` is σ_u = σ_v; σ_w = σ_u (0.177 + 0.000823 h)^0.4, the 8785C
  low-altitude ratio (σ_w = 0.556 σ_u at 20 m). The study's "σ = 3.6 km/h" is read as the
  horizontal intensity.
* The mean speed is taken as given at the conductor height (no log profile applied) and
  is also the frozen-field speed ``V = max(U, min_airspeed_m_s)`` (a vehicle hovering in
  the mean wind; PHYSICS.md 1.4 frozen-field caveat).

Synthesis (PHYSICS.md 1.4a)
---------------------------
Each component is white noise through a rational forming filter: the lead-lag cascade
``G(s̃) = Π(1 + s̃/z_k) / Π(1 + s̃/p_j)``, ``s̃ = a L s / V``, unit DC gain (3 zeros,
4 poles, |G|² within 0.24 dB (u) / 0.50 dB (v, w) of the exact shapes over
s̃ ∈ [1e-3, 3e3]; stationary variance 1.0038 σ² (u), 1.0034 σ² (v, w)). Gains
``σ_u √(2 L_u / V)``, ``σ_v √(L_v / V)``, ``σ_w √(L_w / V)`` on noise of unit two-sided
intensity (no π, PHYSICS.md warning). The filter is realised in modal form (partial
fractions, distinct real poles λ_j = p_j / τ, τ = a L / V), with states scaled to unit
stationary variance. Because A is diagonal the exact discretisation is closed form:
``Φ = diag(exp(−λ dt))``, ``Q_d = ∫_0^dt e^{At} B Bᵀ e^{Aᵀt} dt`` (what the Van Loan
block-matrix exponential gives, cross-checked in the tests) and the stationary covariance
``P`` solves both the continuous and the discrete Lyapunov equations. So
``x_{k+1} = Φ x_k + S ξ_k``, ``S Sᵀ = Q_d``, ``ξ ~ N(0, I)`` is exact in distribution at
any dt: no pole is dropped, even one above the Nyquist frequency (its state simply
decorrelates within a step; the point samples then alias, as samples of the continuous
process do). The fit follows the exact spectrum up to s̃ ≈ 3e3 (u at 20 m, 5.6 m/s mean
wind: 17 Hz); beyond the last pole it rolls off as f^-2 instead of f^-5/3
(−1.7 dB at s̃ = 1e4).

``Q_d`` is numerically rank-deficient at small dt (one noise input drives four states), so
``S`` is computed as a rank-robust lower-triangular factor (eigen square root, then QR)
rather than by ``numpy.linalg.cholesky``, which fails there.

Ordering: ``wind_step_t`` first advances the state (``x ← Φ x + S ξ``) and then returns the
wind of the new state, i.e. the value to hold over the physics step being taken.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from scipy import special

from sim_bridge.physics import _validate
from sim_bridge.physics._jit import PARALLEL_MIN_BATCH, batch_drivers, jit
from sim_bridge.physics.constants import FT_PER_M
from sim_bridge.physics.errors import ParameterError

VK_A = math.gamma(1.0 / 3.0) / (math.sqrt(math.pi) * math.gamma(5.0 / 6.0))
"""Von Kármán constant a = 1.33899 that makes every spectrum integrate to σ² exactly."""

MIN_ALTITUDE_M = 10.0 / FT_PER_M
"""Heights below 10 ft (3.048 m) are clamped to it inside the MIL formulas."""

MAX_ALTITUDE_M = 1000.0 / FT_PER_M
"""Upper end (1000 ft = 304.8 m) of the MIL-F-8785C low-altitude model."""

COMPONENTS = ("u", "v", "w")
"""Turbulence axes, in the order of the component axis of every (…, 3) array here."""

N_STATES = 4
"""Filter states per component (3 zeros, 4 poles)."""

# Lead-lag cascade fits in s̃ = a L s / V (PHYSICS.md 1.4a), per component u, v, w.
_ZEROS = np.array([[5.92, 63.07, 692.8], [0.3617, 21.91, 402.0], [0.3617, 21.91, 402.0]])
_POLES = np.array([[1.145, 8.744, 93.76, 1052.0], [0.4103, 1.97, 35.53, 659.5],
                   [0.4103, 1.97, 35.53, 659.5]])


def _normalised_residues() -> np.ndarray:
    """(3, 4) residues ρ_j of G(s̃) = Σ ρ_j / (s̃ + p_j)."""
    out = np.empty((3, N_STATES))
    for c in range(3):
        z, p = _ZEROS[c], _POLES[c]
        k = np.prod(p) / np.prod(z)
        for j in range(N_STATES):
            out[c, j] = k * np.prod(z - p[j]) / np.prod(np.delete(p, j) - p[j])
    return out


_RESIDUES = _normalised_residues()
_GAIN2_FACTOR = np.array([2.0, 1.0, 1.0])  # gain² = factor σ² L / V (u carries the 2)
for _arr in (_ZEROS, _POLES, _RESIDUES, _GAIN2_FACTOR):
    _arr.setflags(write=False)


# ---- parameters ---------------------------------------------------------------------------


class _WindParamsFields(NamedTuple):
    mean_speed_m_s: float = 10.0 / 3.6
    from_deg: float = 90.0
    sigma_m_s: float = 1.0
    altitude_m: float = 20.0
    min_airspeed_m_s: float = 1.0


class WindParams(_WindParamsFields):
    """Mean wind and turbulence of one trajectory.

    Fields (defaults from DESIGN.md "wind" and PHYSICS.md 1):

    * ``mean_speed_m_s`` — mean wind speed at the conductor height, m/s, ≥ 0.
      Default 10 km/h (2.78 m/s); the study runs 5/10/15/20 km/h.
    * ``from_deg`` — direction the mean wind comes from, deg clockwise from north
      (ArduPilot ``SIM_WIND_DIR``). Default 90 (from the east, perpendicular to a
      north–south conductor: the worst case of DESIGN.md).
    * ``sigma_m_s`` — turbulence intensity σ_u = σ_v, m/s, ≥ 0. Default 1.0 (3.6 km/h,
      DESIGN.md); σ_w follows from the 8785C ratio (module docstring).
    * ``altitude_m`` — height of the conductor above ground, m, in [0, 304.8]
      (clamped to ≥ 3.048 m inside the formulas). Default 20.
    * ``min_airspeed_m_s`` — lower clamp of the frozen-field speed V, m/s, > 0.
      Default 1.0 (PHYSICS.md 1.4).
    """

    __slots__ = ()

    def __new__(cls, *args: float, **kwargs: float) -> WindParams:
        self = super().__new__(cls, *args, **kwargs)
        return super().__new__(
            cls,
            _validate.non_negative("mean_speed_m_s", self.mean_speed_m_s),
            _validate.finite("from_deg", self.from_deg),
            _validate.non_negative("sigma_m_s", self.sigma_m_s),
            _validate.in_range("altitude_m", self.altitude_m, 0.0, MAX_ALTITUDE_M),
            _validate.positive("min_airspeed_m_s", self.min_airspeed_m_s),
        )


# ---- analytic model (numpy, broadcasting) -----------------------------------------------------


def _clamped_altitude_ft(altitude_m: np.ndarray | float) -> np.ndarray:
    return np.maximum(np.asarray(altitude_m, dtype=np.float64) * FT_PER_M, 10.0)


def scale_lengths_m(altitude_m: np.ndarray | float) -> np.ndarray:
    """8785C low-altitude scale lengths (L_u, L_v, L_w), m; shape ``altitude.shape + (3,)``."""
    h_ft = _clamped_altitude_ft(altitude_m)
    l_u = h_ft / (0.177 + 0.000823 * h_ft) ** 1.2 / FT_PER_M
    return np.stack([l_u, l_u, h_ft / FT_PER_M], axis=-1)


def sigma_w_ratio(altitude_m: np.ndarray | float) -> np.ndarray:
    """σ_w / σ_u = (0.177 + 0.000823 h_ft)^0.4 (8785C low altitude, h clamped ≥ 10 ft)."""
    return (0.177 + 0.000823 * _clamped_altitude_ft(altitude_m)) ** 0.4


def turbulence_sigmas_m_s(sigma_m_s: np.ndarray | float, altitude_m: np.ndarray | float
                          ) -> np.ndarray:
    """(σ_u, σ_v, σ_w), m/s, for horizontal intensity ``sigma_m_s``; shape ``… + (3,)``."""
    s = np.asarray(sigma_m_s, dtype=np.float64)
    s, r = np.broadcast_arrays(s, sigma_w_ratio(altitude_m))
    return np.stack([s, s, s * r], axis=-1)


def _component_index(component: str) -> int:
    try:
        return COMPONENTS.index(component)
    except ValueError as exc:
        raise ParameterError(f"component must be one of {COMPONENTS}, got {component!r}") from exc


def von_karman_psd_spatial(component: str, omega_rad_m: np.ndarray | float,
                           sigma_m_s: np.ndarray | float, length_m: np.ndarray | float
                           ) -> np.ndarray:
    """One-sided 8785C spectrum Φ(Ω), (m/s)²/(rad/m), over Ω ≥ 0 in rad/m."""
    c = _component_index(component)
    x2 = (VK_A * np.asarray(length_m) * np.asarray(omega_rad_m)) ** 2
    s2l = np.asarray(sigma_m_s) ** 2 * np.asarray(length_m) / math.pi
    if c == 0:
        return 2.0 * s2l / (1.0 + x2) ** (5.0 / 6.0)
    return s2l * (1.0 + (8.0 / 3.0) * x2) / (1.0 + x2) ** (11.0 / 6.0)


def von_karman_psd_temporal(component: str, omega_rad_s: np.ndarray | float,
                            sigma_m_s: np.ndarray | float, length_m: np.ndarray | float,
                            airspeed_m_s: np.ndarray | float) -> np.ndarray:
    """Frozen-field temporal spectrum Φ_t(ω) = Φ(ω/V)/V, (m/s)²/(rad/s), one-sided.

    ``scipy.signal.welch`` (one-sided, per Hz) estimates ``2π Φ_t(2π f)``.
    """
    v = np.asarray(airspeed_m_s, dtype=np.float64)
    return von_karman_psd_spatial(component, np.asarray(omega_rad_s) / v, sigma_m_s,
                                  length_m) / v


def forming_filter_gain2(component: str, s_norm: np.ndarray | float) -> np.ndarray:
    """|G(j s̃)|² of the lead-lag fit used for synthesis (unit at s̃ = 0)."""
    c = _component_index(component)
    s = 1j * np.asarray(s_norm, dtype=np.float64)[..., None]
    g = np.prod(1.0 + s / _ZEROS[c], axis=-1) / np.prod(1.0 + s / _POLES[c], axis=-1)
    return np.abs(g) ** 2


def forming_filter_psd_temporal(component: str, omega_rad_s: np.ndarray | float,
                                sigma_m_s: np.ndarray | float, length_m: np.ndarray | float,
                                airspeed_m_s: np.ndarray | float) -> np.ndarray:
    """Temporal spectrum the synthesis actually produces (continuous time), as
    ``von_karman_psd_temporal`` but with the exact shape replaced by the fit."""
    v = np.asarray(airspeed_m_s, dtype=np.float64)
    dc = von_karman_psd_temporal(component, 0.0, sigma_m_s, length_m, v)
    s_norm = VK_A * np.asarray(length_m) * np.asarray(omega_rad_s) / v
    return dc * forming_filter_gain2(component, s_norm)


def von_karman_autocorrelation(component: str, lag_m: np.ndarray | float,
                               sigma_m_s: np.ndarray | float, length_m: np.ndarray | float
                               ) -> np.ndarray:
    """Spatial autocorrelation R(ξ), (m/s)², the cosine transform of the 8785C spectrum.

    u: σ² c z^{1/3} K_{1/3}(z); v, w: σ² c [z^{1/3} K_{1/3}(z) − z^{4/3} K_{2/3}(z) / 2],
    with c = 2^{2/3}/Γ(1/3), z = |ξ| / (a L). Integral scale L (u), L/2 (v, w).
    """
    c = _component_index(component)
    z = np.abs(np.asarray(lag_m, dtype=np.float64)) / (VK_A * np.asarray(length_m))
    pos = z > 0.0
    zs = np.where(pos, z, 1.0)
    shape = zs ** (1.0 / 3.0) * special.kv(1.0 / 3.0, zs)
    if c > 0:
        shape = shape - 0.5 * zs ** (4.0 / 3.0) * special.kv(2.0 / 3.0, zs)
    rho = np.where(pos, 2.0 ** (2.0 / 3.0) / math.gamma(1.0 / 3.0) * shape, 1.0)
    return np.asarray(sigma_m_s) ** 2 * rho


# ---- filter design ----------------------------------------------------------------------------


class WindFilter(NamedTuple):
    """Per-trajectory discrete forming filters (build with ``design_wind_filter``).

    Arrays are float64, read-only, batch-first (N trajectories, 3 components u, v, w,
    4 states):

    * ``phi (N, 3, 4, 4)`` — state transition Φ = expm(A dt) (diagonal here).
    * ``chol (N, 3, 4, 4)`` — lower-triangular S with S Sᵀ = Q_d (driving noise ξ ~ N(0, I)).
    * ``c_out (N, 3, 4)`` — output row: turbulence component = c_out · x, m/s.
    * ``mean_ned_m_s (N, 3)`` — mean wind (air velocity, blowing *to*) in NED, m/s.
    * ``axes_ned (N, 3, 3)`` — columns: NED unit vectors of the u, v, w turbulence axes.
    * ``stat_chol (N, 3, 4, 4)`` — factor of the stationary state covariance P
      (P = Φ P Φᵀ + Q_d), for ``wind_initial_state``.
    * ``sigma_m_s (N, 3)`` — target σ_u, σ_v, σ_w; ``length_m (N, 3)`` — L_u, L_v, L_w
      (8785C); ``airspeed_m_s (N,)`` — frozen-field V; ``dt_s`` — the step it was built for.
    """

    phi: np.ndarray
    chol: np.ndarray
    c_out: np.ndarray
    mean_ned_m_s: np.ndarray
    axes_ned: np.ndarray
    stat_chol: np.ndarray
    sigma_m_s: np.ndarray
    length_m: np.ndarray
    airspeed_m_s: np.ndarray
    dt_s: float


def _psd_cholesky(m: np.ndarray) -> np.ndarray:
    """Lower-triangular L, diagonal ≥ 0, with L Lᵀ = m for symmetric PSD (…, n, n).

    Robust to (numerical) rank deficiency, where ``numpy.linalg.cholesky`` fails or a
    pivot-dropping Cholesky loses O(√eps) off-diagonal terms: take the eigen square root
    S = U √max(Λ, 0) (backward error O(eps ‖m‖)), then re-triangularise with Sᵀ = Q R,
    L = Rᵀ. L does not depend on the eigenvectors' signs.
    """
    w, u = np.linalg.eigh(m)
    s = u * np.sqrt(np.clip(w, 0.0, None))[..., None, :]
    r = np.linalg.qr(np.swapaxes(s, -1, -2), mode="r")
    sign = np.where(np.diagonal(r, axis1=-2, axis2=-1) < 0.0, -1.0, 1.0)
    return np.swapaxes(r * sign[..., :, None], -1, -2)


def _batch_field(name: str, value: np.ndarray | float, lo: float, hi: float,
                 strict_lo: bool = False) -> np.ndarray:
    arr = _validate.finite_array(name, np.atleast_1d(value))
    if arr.ndim != 1:
        raise ParameterError(f"{name} must be a scalar or a 1-D array, got shape {arr.shape}")
    bad = (arr <= lo) if strict_lo else (arr < lo)
    if np.any(bad | (arr > hi)):
        rel = ">" if strict_lo else ">="
        raise ParameterError(f"{name} must be {rel} {lo} and <= {hi} everywhere, got {arr!r}")
    return arr


def _readonly(*arrays: np.ndarray) -> None:
    for a in arrays:
        a.setflags(write=False)


def design_wind_filter(mean_speed_m_s: np.ndarray | float, from_deg: np.ndarray | float,
                       sigma_m_s: np.ndarray | float, altitude_m: np.ndarray | float,
                       dt_s: float, min_airspeed_m_s: np.ndarray | float = 1.0) -> WindFilter:
    """Build the exact discrete filters for N trajectories.

    Every parameter is a scalar or an (N,) array (broadcast together; meanings and
    units as in ``WindParams``); ``dt_s`` is the common step (0 < dt ≤ 0.1 s). Raises
    ParameterError on NaN, negative speed/σ/altitude, altitude above 304.8 m,
    min_airspeed ≤ 0, a bad dt or shapes that do not broadcast.
    """
    dt = _validate.time_step("dt_s", dt_s)
    fields = (
        _batch_field("mean_speed_m_s", mean_speed_m_s, 0.0, math.inf),
        _batch_field("from_deg", from_deg, -math.inf, math.inf),
        _batch_field("sigma_m_s", sigma_m_s, 0.0, math.inf),
        _batch_field("altitude_m", altitude_m, 0.0, MAX_ALTITUDE_M),
        _batch_field("min_airspeed_m_s", min_airspeed_m_s, 0.0, math.inf, strict_lo=True),
    )
    try:
        speed, frm, sigma, alt, vmin = (np.array(a) for a in np.broadcast_arrays(*fields))
    except ValueError as exc:
        raise ParameterError(f"wind parameters do not broadcast: {exc}") from exc

    airspeed = np.maximum(speed, vmin)                                    # (N,)
    length = scale_lengths_m(alt)                                         # (N, 3)
    sig = turbulence_sigmas_m_s(sigma, alt)                               # (N, 3)
    tau = VK_A * length / airspeed[:, None]                               # (N, 3) s
    lam = _POLES[None] / tau[..., None]                                   # (N, 3, 4) rad/s
    gain = sig * np.sqrt(_GAIN2_FACTOR * length / airspeed[:, None])      # (N, 3)
    # States scaled to unit stationary variance: x̃_j = √(2 λ_j) x_j.
    c_out = gain[..., None] * (_RESIDUES[None] / tau[..., None]) / np.sqrt(2.0 * lam)
    lsum = lam[..., :, None] + lam[..., None, :]
    root = 2.0 * np.sqrt(lam[..., :, None] * lam[..., None, :])
    p_stat = root / lsum
    q_d = -root * np.expm1(-lsum * dt) / lsum
    phi = np.zeros_like(q_d)
    idx = np.arange(N_STATES)
    phi[..., idx, idx] = np.exp(-lam * dt)

    to = np.deg2rad(frm + 180.0)
    u_ax = np.stack([np.cos(to), np.sin(to), np.zeros_like(to)], axis=-1)
    v_ax = np.stack([-np.sin(to), np.cos(to), np.zeros_like(to)], axis=-1)
    w_ax = np.broadcast_to([0.0, 0.0, 1.0], u_ax.shape)
    axes = np.stack([u_ax, v_ax, w_ax], axis=-1)
    mean = speed[:, None] * u_ax

    chol, stat_chol = _psd_cholesky(q_d), _psd_cholesky(p_stat)
    _readonly(phi, chol, c_out, mean, axes, stat_chol, sig, length, airspeed)
    return WindFilter(phi, chol, c_out, mean, axes, stat_chol, sig, length, airspeed, dt)


def design_wind_filter_from(params: WindParams, n: int, dt_s: float) -> WindFilter:
    """``design_wind_filter`` for ``n`` trajectories sharing one ``WindParams``."""
    if int(n) < 1:
        raise ParameterError(f"n must be >= 1, got {n!r}")
    ones = np.ones(int(n))
    return design_wind_filter(params.mean_speed_m_s * ones, params.from_deg, params.sigma_m_s,
                              params.altitude_m, dt_s, params.min_airspeed_m_s)


# ---- randomness -------------------------------------------------------------------------------


def _check_rngs(filt: WindFilter | None, rngs: Sequence[np.random.Generator]) -> int:
    n = len(rngs)
    if filt is not None and n != filt.phi.shape[0]:
        raise ParameterError(f"need one Generator per trajectory ({filt.phi.shape[0]}), got {n}")
    return n


def wind_initial_state(filt: WindFilter, rngs: Sequence[np.random.Generator]) -> np.ndarray:
    """(N, 3, 4) state drawn from the stationary distribution (12 normals per Generator)."""
    n = _check_rngs(filt, rngs)
    xi = np.empty((n, 3, N_STATES))
    for i, rng in enumerate(rngs):
        rng.standard_normal(out=xi[i])
    return np.einsum("ncij,ncj->nci", filt.stat_chol, xi)


def draw_wind_noise(rngs: Sequence[np.random.Generator], n_steps: int) -> np.ndarray:
    """(N, n_steps, 3, 4) standard normals, trajectory i from ``rngs[i]`` only.

    Successive calls continue each stream, so drawing in time chunks gives the same
    numbers as one draw.
    """
    n = _check_rngs(None, rngs)
    out = np.empty((n, int(n_steps), 3, N_STATES))
    for i, rng in enumerate(rngs):
        rng.standard_normal(out=out[i])
    return out


# ---- kernels ----------------------------------------------------------------------------------


@jit
def wind_step_t(phi_i, chol_i, c_out_i, mean_i, axes_i, x_i, xi_i):
    """Advance one trajectory's (3, 4) state ``x_i`` in place with noise ``xi_i`` (3, 4),
    then return its NED wind (wn, we, wd), m/s: mean + turbulence of the new state.

    Uses the structure ``design_wind_filter`` guarantees (modal form): ``phi`` diagonal and
    ``chol`` lower triangular (``test_filter_matrices_are_modal`` pins it), so a step costs
    4 + 10 multiply-adds per component instead of 32.
    """
    wn = mean_i[0]
    we = mean_i[1]
    wd = mean_i[2]
    for c in range(3):
        e0 = xi_i[c, 0]
        e1 = xi_i[c, 1]
        e2 = xi_i[c, 2]
        e3 = xi_i[c, 3]
        n0 = phi_i[c, 0, 0] * x_i[c, 0] + chol_i[c, 0, 0] * e0
        n1 = phi_i[c, 1, 1] * x_i[c, 1] + (chol_i[c, 1, 0] * e0 + chol_i[c, 1, 1] * e1)
        n2 = phi_i[c, 2, 2] * x_i[c, 2] + (chol_i[c, 2, 0] * e0 + chol_i[c, 2, 1] * e1
                                           + chol_i[c, 2, 2] * e2)
        n3 = phi_i[c, 3, 3] * x_i[c, 3] + (chol_i[c, 3, 0] * e0 + chol_i[c, 3, 1] * e1
                                           + chol_i[c, 3, 2] * e2 + chol_i[c, 3, 3] * e3)
        x_i[c, 0] = n0
        x_i[c, 1] = n1
        x_i[c, 2] = n2
        x_i[c, 3] = n3
        t = c_out_i[c, 0] * n0 + c_out_i[c, 1] * n1 + c_out_i[c, 2] * n2 + c_out_i[c, 3] * n3
        wn += axes_i[0, c] * t
        we += axes_i[1, c] * t
        wd += axes_i[2, c] * t
    return wn, we, wd


def _simulate_wind_driver(lo, hi, phi, chol, c_out, mean, axes, x, noise, out):
    for i in range(lo, hi):
        for k in range(noise.shape[1]):
            wn, we, wd = wind_step_t(phi[i], chol[i], c_out[i], mean[i], axes[i], x[i],
                                     noise[i, k])
            out[i, k, 0] = wn
            out[i, k, 1] = we
            out[i, k, 2] = wd


_simulate_serial, _simulate_parallel = batch_drivers(_simulate_wind_driver)


def simulate_wind(filt: WindFilter, x0: np.ndarray, noise: np.ndarray,
                  parallel: bool | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Run ``n_steps`` steps: ``x0 (N, 3, 4)``, ``noise (N, n_steps, 3, 4)`` →
    ``(wind_ned_m_s (N, n_steps, 3), x_final (N, 3, 4))``. ``x0`` is not modified.

    ``parallel=None`` picks the threaded driver for N ≥ PARALLEL_MIN_BATCH; both give
    identical numbers.
    """
    n = filt.phi.shape[0]
    x = np.array(x0, dtype=np.float64, order="C")
    xi = np.ascontiguousarray(noise, dtype=np.float64)
    if x.shape != (n, 3, N_STATES) or xi.ndim != 4 or xi.shape[0] != n or \
            xi.shape[2:] != (3, N_STATES):
        raise ParameterError(f"x0 must be ({n}, 3, 4) and noise ({n}, n_steps, 3, 4); "
                             f"got {x.shape} and {xi.shape}")
    out = np.empty((n, xi.shape[1], 3))
    use_parallel = n >= PARALLEL_MIN_BATCH if parallel is None else parallel
    driver = _simulate_parallel if use_parallel else _simulate_serial
    driver(n, filt.phi, filt.chol, filt.c_out, filt.mean_ned_m_s, filt.axes_ned, x, xi, out)
    return out, x


def wind_output(filt: WindFilter, x: np.ndarray) -> np.ndarray:
    """(N, 3) NED wind of state ``x (N, 3, 4)`` without advancing it (e.g. at t = 0)."""
    turb = np.einsum("ncj,ncj->nc", filt.c_out, x)
    return filt.mean_ned_m_s + np.einsum("nec,nc->ne", filt.axes_ned, turb)


def turbulence_components(filt: WindFilter, wind_ned_m_s: np.ndarray) -> np.ndarray:
    """(N, n_steps, 3) NED wind → turbulence along the u, v, w axes (mean removed)."""
    d = wind_ned_m_s - filt.mean_ned_m_s[:, None, :]
    return np.einsum("nke,nec->nkc", d, filt.axes_ned)
