"""Von Kármán turbulence: analytic spectra, forming-filter design, synthesis statistics."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate, signal

from sim_bridge.physics import wind
from sim_bridge.physics.errors import ParameterError
from sim_bridge.physics.wind import (
    VK_A,
    WindParams,
    design_wind_filter,
    design_wind_filter_from,
    draw_wind_noise,
    simulate_wind,
    turbulence_components,
    wind_initial_state,
    wind_output,
    wind_step_t,
)


def _rngs(n: int, base: int = 1234) -> list[np.random.Generator]:
    return [np.random.default_rng([base, i]) for i in range(n)]


def _run_chunked(filt, rngs, n_steps, chunk, x0=None):
    """Yield turbulence components (N, chunk, 3) chunk by chunk (bounded memory)."""
    x = wind_initial_state(filt, rngs) if x0 is None else x0
    for start in range(0, n_steps, chunk):
        w, x = simulate_wind(filt, x, draw_wind_noise(rngs, min(chunk, n_steps - start)))
        yield turbulence_components(filt, w)


def _stationary_cov(filt):
    return np.einsum("ncij,nckj->ncik", filt.stat_chol, filt.stat_chol)


# ---- analytic model ---------------------------------------------------------------------------


def test_von_karman_constant_makes_spectra_integrate_to_sigma2():
    """a = Γ(1/3)/(√π Γ(5/6)) = 1.33899 and every spatial spectrum integrates to σ²."""
    assert abs(VK_A - 1.33899) < 1e-5
    for comp in ("u", "v", "w"):
        val, _ = integrate.quad(lambda om, c=comp: wind.von_karman_psd_spatial(c, om, 2.0, 3.0),
                                0.0, np.inf, limit=200)
        assert val == pytest.approx(4.0, rel=1e-7)


def test_golden_temporal_dc_values():
    """Unit σ, L/V = 1 s: Φ_t,u(0) = 2/π, Φ_t,v(0) = Φ_t,w(0) = 1/π (m/s)²/(rad/s)."""
    assert wind.von_karman_psd_temporal("u", 0.0, 1.0, 10.0, 10.0) == pytest.approx(2 / math.pi)
    assert wind.von_karman_psd_temporal("v", 0.0, 1.0, 10.0, 10.0) == pytest.approx(1 / math.pi)
    assert wind.von_karman_psd_temporal("w", 0.0, 1.0, 7.0, 7.0) == pytest.approx(1 / math.pi)


def test_temporal_spectrum_is_frozen_field_and_integrates_to_sigma2():
    """Φ_t(ω) = Φ(ω/V)/V, and its integral over ω is σ² too."""
    om = np.array([0.1, 1.0, 7.0])
    np.testing.assert_allclose(wind.von_karman_psd_temporal("v", om, 1.5, 40.0, 4.0),
                               wind.von_karman_psd_spatial("v", om / 4.0, 1.5, 40.0) / 4.0)
    val, _ = integrate.quad(lambda w: wind.von_karman_psd_temporal("u", w, 1.5, 40.0, 4.0),
                            0.0, np.inf, limit=200)
    assert val == pytest.approx(2.25, rel=1e-7)


@pytest.mark.parametrize("comp", ["u", "w"])
def test_autocorrelation_is_cosine_transform_of_spectrum(comp):
    """The Bessel-form R(ξ) equals ∫ Φ(Ω) cos(Ωξ) dΩ (and R(0) = σ²)."""
    sigma, length = 1.3, 2.0
    assert wind.von_karman_autocorrelation(comp, 0.0, sigma, length) == pytest.approx(sigma**2)
    for lag in (0.2, 1.0, 3.0, 8.0):
        ref, _ = integrate.quad(lambda om: wind.von_karman_psd_spatial(comp, om, sigma, length),
                                0.0, np.inf, weight="cos", wvar=lag)
        got = wind.von_karman_autocorrelation(comp, lag, sigma, length)
        assert got == pytest.approx(ref, abs=1e-8)


def test_autocorrelation_integral_scales():
    """Integral scale is L for u and L/2 for v, w (8785C lengths)."""
    for comp, expected in (("u", 5.0), ("v", 2.5)):
        val, _ = integrate.quad(lambda x, c=comp: wind.von_karman_autocorrelation(c, x, 1.0, 5.0),
                                0.0, np.inf, limit=200)
        assert val == pytest.approx(expected, rel=1e-6)


@pytest.mark.parametrize(("h_m", "l_u_m", "ratio"),
                         [(5, 36.6, 1.94), (10, 67.4, 1.89), (20, 116.1, 1.80), (30, 152.5, 1.72),
                          (50, 202.3, 1.59)])
def test_low_altitude_parameters_match_physics_table(h_m, l_u_m, ratio):
    """L_u = L_v, L_w = h and σ_u/σ_w reproduce the PHYSICS.md 1.2 table."""
    lengths = wind.scale_lengths_m(float(h_m))
    assert lengths[0] == pytest.approx(l_u_m, abs=0.05)
    assert lengths[1] == lengths[0]
    assert lengths[2] == pytest.approx(h_m)
    assert 1.0 / wind.sigma_w_ratio(float(h_m)) == pytest.approx(ratio, abs=0.005)
    np.testing.assert_allclose(wind.turbulence_sigmas_m_s(2.0, float(h_m)),
                               [2.0, 2.0, 2.0 * wind.sigma_w_ratio(float(h_m))])


def test_altitude_is_clamped_to_ten_feet():
    """Below 10 ft (3.048 m) the lengths and σ ratio are those of 10 ft."""
    np.testing.assert_allclose(wind.scale_lengths_m(np.array([0.0, 1.0])),
                               np.repeat(wind.scale_lengths_m(3.048)[None], 2, axis=0))
    assert wind.sigma_w_ratio(0.0) == pytest.approx(wind.sigma_w_ratio(3.048))


@pytest.mark.parametrize(("comp", "max_db"), [("u", 0.24), ("v", 0.50), ("w", 0.50)])
def test_leadlag_fit_within_stated_db_of_exact_shape(comp, max_db):
    """The PHYSICS.md 1.4 lead-lag fit: |G|² within 0.24 dB (u) / 0.50 dB (v, w) of the
    exact shape over s̃ ∈ [1e-3, 3e3], unit at DC."""
    x = np.logspace(-3, math.log10(3e3), 4001)
    exact = wind.von_karman_psd_spatial(comp, x / VK_A, 1.0, 1.0) / \
        wind.von_karman_psd_spatial(comp, 0.0, 1.0, 1.0)
    err_db = 10 * np.log10(wind.forming_filter_gain2(comp, x) / exact)
    assert np.max(np.abs(err_db)) < max_db
    assert wind.forming_filter_gain2(comp, 0.0) == pytest.approx(1.0)


# ---- filter design ----------------------------------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(speed=st.floats(0.0, 25.0), alt=st.floats(0.0, 300.0), sigma=st.floats(0.1, 5.0),
       dt=st.sampled_from([1 / 1200, 1 / 400, 1 / 50, 0.1]))
def test_filter_stationary_variance_is_sigma2(speed, alt, sigma, dt):
    """Stationary output variance c P cᵀ is σ² × 1.0038 (u) / 1.0034 (v, w) for any
    condition and any dt (the fit's variance ratio, no dt dependence)."""
    filt = design_wind_filter(speed, 30.0, sigma, alt, dt)
    var = np.einsum("nci,ncij,ncj->nc", filt.c_out, _stationary_cov(filt), filt.c_out)
    np.testing.assert_allclose(var / filt.sigma_m_s**2, [[1.00382, 1.00340, 1.00340]], rtol=2e-5)


def test_exact_discretisation_matches_van_loan():
    """Φ and S Sᵀ equal expm(A dt) and the Van Loan Q_d of the modal forming filter."""
    dt = 1 / 400
    filt = design_wind_filter(4.0, 90.0, 1.0, 10.0, dt)
    for c in range(3):
        lam = -np.log(np.diag(filt.phi[0, c])) / dt
        a = -np.diag(lam)
        b = np.sqrt(2.0 * lam)[:, None]  # states scaled to unit stationary variance
        m = np.zeros((8, 8))
        m[:4, :4], m[:4, 4:], m[4:, 4:] = -a, b @ b.T, a.T
        e = scipy.linalg.expm(m * dt)
        phi_ref = e[4:, 4:].T
        q_ref = phi_ref @ e[:4, 4:]
        np.testing.assert_allclose(filt.phi[0, c], phi_ref, atol=1e-12)
        s = filt.chol[0, c]
        np.testing.assert_allclose(s @ s.T, q_ref, rtol=1e-9, atol=1e-15)
        assert np.allclose(np.triu(s, 1), 0.0)


@pytest.mark.parametrize("dt", [1 / 1000, 1 / 400, 1 / 200, 0.1])
def test_stationary_covariance_solves_discrete_lyapunov(dt):
    """P = Φ P Φᵀ + Q_d, so the stationary draw stays stationary under the update."""
    filt = design_wind_filter(np.array([0.0, 3.0, 20.0]), 0.0, 1.0, np.array([2.0, 20.0, 60.0]),
                              dt)
    p = _stationary_cov(filt)
    q = np.einsum("ncij,nckj->ncik", filt.chol, filt.chol)
    ref = np.array([[scipy.linalg.solve_discrete_lyapunov(filt.phi[n, c], q[n, c])
                     for c in range(3)] for n in range(3)])
    np.testing.assert_allclose(p, ref, atol=1e-8)
    np.testing.assert_allclose(p, filt.phi @ p @ np.swapaxes(filt.phi, -1, -2) + q, atol=1e-13)


@pytest.mark.parametrize(("speed", "alt"), [(5.0, 20.0), (1.4, 5.0)])
def test_filter_autocorrelation_follows_bessel_form(speed, alt):
    """The discrete filter's exact autocorrelation c Φᵏ P cᵀ tracks the Von Kármán Bessel
    form within 0.011 σ² (u) / 0.013 σ² (v, w) at lags up to 5 L (measured 0.0096/0.0122,
    the same at every condition: the error is the fit's, in normalised lag)."""
    dt = 0.05
    filt = design_wind_filter(speed, 0.0, 1.0, alt, dt)
    p = _stationary_cov(filt)[0]
    for c, (comp, tol) in enumerate((("u", 0.011), ("v", 0.013), ("w", 0.013))):
        length, v_ms, sig = filt.length_m[0, c], filt.airspeed_m_s[0], filt.sigma_m_s[0, c]
        k = np.unique(np.geomspace(1, 5 * length / (v_ms * dt), 60).astype(int))
        lam = np.diag(filt.phi[0, c])
        r = np.einsum("j,kj,ji,i->k", filt.c_out[0, c], lam[None, :] ** k[:, None], p[c],
                      filt.c_out[0, c])
        ref = wind.von_karman_autocorrelation(comp, v_ms * dt * k, sig, length)
        assert np.max(np.abs(r - ref)) < tol * sig**2


def test_mean_wind_from_east_blows_toward_west():
    """from_deg is where the wind comes from: 90 → (0, −U, 0) in NED, 0 → (−U, 0, 0)."""
    filt = design_wind_filter(3.0, np.array([90.0, 0.0, 180.0, 270.0]), 1.0, 20.0, 0.01)
    np.testing.assert_allclose(filt.mean_ned_m_s, [[0, -3, 0], [-3, 0, 0], [3, 0, 0], [0, 3, 0]],
                               atol=1e-12)


def test_turbulence_axes_are_right_handed_with_u_downwind_and_w_down():
    """axes columns (u, v, w): orthonormal, det +1, u along the mean wind, w = NED down."""
    filt = design_wind_filter(5.0, np.array([13.0, 250.0]), 1.0, 20.0, 0.01)
    for ax, mean in zip(filt.axes_ned, filt.mean_ned_m_s, strict=True):
        np.testing.assert_allclose(ax.T @ ax, np.eye(3), atol=1e-12)
        assert np.linalg.det(ax) == pytest.approx(1.0)
        np.testing.assert_allclose(ax[:, 0] * 5.0, mean, atol=1e-12)
        np.testing.assert_allclose(ax[:, 2], [0, 0, 1])


def test_zero_mean_wind_uses_min_airspeed():
    """U = 0 gives zero mean and a valid filter designed at V = min_airspeed."""
    filt = design_wind_filter(0.0, 90.0, 1.0, 20.0, 0.01, min_airspeed_m_s=1.5)
    ref = design_wind_filter(1.5, 90.0, 1.0, 20.0, 0.01)
    assert filt.airspeed_m_s[0] == 1.5
    np.testing.assert_array_equal(filt.mean_ned_m_s, 0.0)
    np.testing.assert_allclose(filt.c_out, ref.c_out)
    np.testing.assert_allclose(filt.phi, ref.phi)
    assert all(np.all(np.isfinite(a)) for a in filt[:6])


def test_design_from_params_replicates_rows():
    """design_wind_filter_from(params, n, dt) has n identical rows of the scalar design."""
    p = WindParams(mean_speed_m_s=4.0, from_deg=45.0, altitude_m=12.0)
    filt = design_wind_filter_from(p, 3, 0.01)
    one = design_wind_filter(4.0, 45.0, 1.0, 12.0, 0.01)
    assert filt.phi.shape == (3, 3, 4, 4)
    for name in ("phi", "chol", "c_out", "mean_ned_m_s", "axes_ned", "stat_chol"):
        np.testing.assert_array_equal(getattr(filt, name), np.repeat(getattr(one, name), 3, 0))


# ---- synthesis statistics ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def long_records():
    """1000 stationary trajectories × 600 s at the study defaults (dt 0.1 s): per-trajectory
    sums of components, squares and cross products."""
    filt = design_wind_filter_from(WindParams(), 1000, 0.1)
    rngs = _rngs(1000, base=99)
    s1 = np.zeros((1000, 3))
    s2 = np.zeros((1000, 3))
    sx = np.zeros((1000, 3))
    n = 0
    for tc in _run_chunked(filt, rngs, 6000, 1000):
        s1 += tc.sum(axis=1)
        s2 += (tc**2).sum(axis=1)
        sx += np.stack([(tc[..., 0] * tc[..., 1]).sum(1), (tc[..., 0] * tc[..., 2]).sum(1),
                        (tc[..., 1] * tc[..., 2]).sum(1)], axis=-1)
        n += tc.shape[1]
    return filt, s1 / n, s2 / n, sx / n


def test_sample_sigma_within_5_percent_over_long_records(long_records):
    """Ensemble-of-records σ_u, σ_v, σ_w within 5 % of the targets (σ_w = 0.556 σ_u at 20 m)."""
    filt, _, m2, _ = long_records
    ratio = np.sqrt(m2.mean(axis=0)) / filt.sigma_m_s[0]
    np.testing.assert_allclose(ratio, 1.0, atol=0.05)


def test_turbulence_has_zero_mean(long_records):
    """Component means are zero within 5 standard errors (and below 0.05 σ)."""
    filt, m1, _, _ = long_records
    se = m1.std(axis=0) / np.sqrt(m1.shape[0])
    mean = m1.mean(axis=0)
    assert np.all(np.abs(mean) < 5 * se)
    assert np.all(np.abs(mean) < 0.05 * filt.sigma_m_s[0])


def test_components_are_uncorrelated(long_records):
    """Correlation coefficients u–v, u–w, v–w below 0.05."""
    _, _, m2, mx = long_records
    s = np.sqrt(m2.mean(axis=0))
    rho = mx.mean(axis=0) / np.array([s[0] * s[1], s[0] * s[2], s[1] * s[2]])
    assert np.all(np.abs(rho) < 0.05)


@pytest.mark.parametrize("dt", [1 / 200, 1 / 400, 1 / 1000])
def test_sigma_independent_of_dt(dt):
    """Started from rest (x = 0, so only the injected noise builds the variance), σ over
    5–10 s is within 5 % of target at every dt (catches the 1/dt scaling bug)."""
    n_traj, n_steps = 1000, round(10.0 / dt)
    filt = design_wind_filter(np.full(n_traj, 20.0), 90.0, 1.0, 0.0, dt)
    x0 = np.zeros((n_traj, 3, 4))
    acc, count, k = np.zeros(3), 0, 0
    for tc in _run_chunked(filt, _rngs(n_traj, base=5), n_steps, 1000, x0=x0):
        keep = tc[:, max(0, round(5.0 / dt) - k):]
        acc += (keep**2).sum(axis=(0, 1))
        count += keep.shape[0] * keep.shape[1]
        k += tc.shape[1]
    np.testing.assert_allclose(np.sqrt(acc / count) / filt.sigma_m_s[0], 1.0, atol=0.05)


@pytest.fixture(scope="module")
def welch_psd():
    """Welch PSD (nperseg 8192, 50 % overlap, Hann, no detrend) averaged over 128 stationary
    trajectories of 655 s at 50 Hz; h = 5 m, U = 20 m/s (L_u/V = 1.8 s, L_w/V = 0.25 s)."""
    n_traj, dt = 128, 0.02
    filt = design_wind_filter(np.full(n_traj, 20.0), 90.0, 1.0, 5.0, dt)
    tc = np.concatenate(list(_run_chunked(filt, _rngs(n_traj, base=3), 32768, 8192)), axis=1)
    freq, pxx = signal.welch(tc, fs=1 / dt, nperseg=8192, noverlap=4096, detrend=False, axis=1)
    return filt, freq, pxx.mean(axis=0)


def _folded_psd_hz(psd_fn, comp, freq, filt, images=200):
    """Expected one-sided PSD per Hz of point samples: Σ_k 2π Φ_t(2π |f + k fs|)."""
    fs = 1.0 / filt.dt_s
    c = ("u", "v", "w").index(comp)
    f_all = np.abs(freq[:, None] + fs * np.arange(-images, images + 1))
    s = psd_fn(comp, 2 * np.pi * f_all, filt.sigma_m_s[0, c], filt.length_m[0, c],
               filt.airspeed_m_s[0])
    return 2 * np.pi * s.sum(axis=1)


@pytest.mark.parametrize("comp", ["u", "v", "w"])
def test_welch_psd_matches_von_karman(welch_psd, comp):
    """Over 0.03–5 Hz (s̃_u 0.4–77, s̃_w 0.06–10) in 1/5-decade bands the Welch PSD is within
    0.4 dB of the forming filter's spectrum (≈ 4σ of the estimate in the lowest band) and
    within 0.9 dB of the exact Von Kármán spectrum (0.5 dB fit + 0.4 dB); both folded."""
    filt, freq, pxx = welch_psd
    c = ("u", "v", "w").index(comp)
    band = (freq >= 0.03) & (freq <= 5.0)
    f = freq[band]
    fit = _folded_psd_hz(wind.forming_filter_psd_temporal, comp, f, filt)
    exact = _folded_psd_hz(wind.von_karman_psd_temporal, comp, f, filt)
    edges = np.logspace(math.log10(0.03), math.log10(5.0), 12)
    which = np.clip(np.searchsorted(edges, f, side="right") - 1, 0, len(edges) - 2)
    for b in range(len(edges) - 1):
        m = which == b
        est = pxx[band, c][m].mean()
        assert abs(10 * np.log10(est / fit[m].mean())) < 0.4, (b, edges[b])
        assert abs(10 * np.log10(est / exact[m].mean())) < 0.9, (b, edges[b])


def test_u_spectrum_has_minus_five_thirds_slope(welch_psd):
    """Log-log slope of the u Welch PSD over 0.5–5 Hz (s̃ 7.7–77, inertial range) is
    −5/3 ± 0.1."""
    _, freq, pxx = welch_psd
    m = (freq >= 0.5) & (freq <= 5.0)
    slope = np.polyfit(np.log(freq[m]), np.log(pxx[m, 0]), 1)[0]
    assert slope == pytest.approx(-5 / 3, abs=0.1)


# ---- reproducibility and batching -------------------------------------------------------------


def _simulate(filt, seeds, n_steps, parallel=None):
    rngs = [np.random.default_rng(s) for s in seeds]
    x0 = wind_initial_state(filt, rngs)
    return simulate_wind(filt, x0, draw_wind_noise(rngs, n_steps), parallel=parallel)


def test_seeds_reproduce_bit_for_bit():
    """Same seeds → identical wind; a different seed → a different record."""
    filt = design_wind_filter_from(WindParams(), 3, 1 / 400)
    a, xa = _simulate(filt, [1, 2, 3], 500)
    b, xb = _simulate(filt, [1, 2, 3], 500)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(xa, xb)
    c, _ = _simulate(filt, [1, 2, 4], 500)
    np.testing.assert_array_equal(a[:2], c[:2])
    assert not np.allclose(a[2], c[2])


def test_batch_of_n_equals_n_batches_of_one():
    """A batch of N mixed conditions (serial and threaded drivers) equals N runs of one,
    same seeds, to 1e-9."""
    speed = np.array([0.0, 1.4, 2.8, 4.2, 5.6])
    frm = np.array([90.0, 0.0, 45.0, 270.0, 123.0])
    alt = np.array([20.0, 5.0, 30.0, 2.0, 100.0])
    sigma = np.array([1.0, 0.5, 2.0, 1.0, 1.0])
    seeds = [11, 12, 13, 14, 15]
    filt = design_wind_filter(speed, frm, sigma, alt, 1 / 400)
    batch_s, x_s = _simulate(filt, seeds, 300, parallel=False)
    batch_p, x_p = _simulate(filt, seeds, 300, parallel=True)
    np.testing.assert_array_equal(batch_s, batch_p)
    np.testing.assert_array_equal(x_s, x_p)
    for i in range(5):
        one = design_wind_filter(speed[i], frm[i], sigma[i], alt[i], 1 / 400)
        w1, x1 = _simulate(one, seeds[i:i + 1], 300)
        np.testing.assert_allclose(batch_s[i], w1[0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(x_s[i], x1[0], rtol=0, atol=1e-9)


def test_time_chunking_equals_one_run():
    """Two chunks carrying x_final equal one run with the same Generators."""
    filt = design_wind_filter_from(WindParams(), 2, 0.01)
    whole, x_whole = _simulate(filt, [5, 6], 200)
    rngs = [np.random.default_rng(s) for s in (5, 6)]
    x = wind_initial_state(filt, rngs)
    w1, x = simulate_wind(filt, x, draw_wind_noise(rngs, 120))
    w2, x = simulate_wind(filt, x, draw_wind_noise(rngs, 80))
    np.testing.assert_array_equal(np.concatenate([w1, w2], axis=1), whole)
    np.testing.assert_array_equal(x, x_whole)


def test_step_kernel_updates_state_then_outputs():
    """wind_step_t returns the wind of the *updated* state and matches simulate_wind."""
    filt = design_wind_filter(3.0, 90.0, 1.0, 20.0, 0.01)
    rng = np.random.default_rng(0)
    x0 = wind_initial_state(filt, [rng])
    xi = rng.standard_normal((1, 1, 3, 4))
    x = x0[0].copy()
    out = wind_step_t(filt.phi[0], filt.chol[0], filt.c_out[0], filt.mean_ned_m_s[0],
                      filt.axes_ned[0], x, xi[0, 0])
    x_ref = np.einsum("cij,cj->ci", filt.phi[0], x0[0]) + \
        np.einsum("cij,cj->ci", filt.chol[0], xi[0, 0])
    np.testing.assert_allclose(x, x_ref, atol=1e-14)
    np.testing.assert_allclose(out, wind_output(filt, x[None])[0], atol=1e-14)
    w, _ = simulate_wind(filt, x0, xi)
    np.testing.assert_allclose(w[0, 0], out, atol=1e-14)
    np.testing.assert_array_equal(x0, wind_initial_state(filt, [np.random.default_rng(0)]))


def test_nan_state_gives_nan_output_without_crash():
    """A NaN in the state propagates to NaN wind (failures are data)."""
    filt = design_wind_filter(3.0, 90.0, 1.0, 20.0, 0.01)
    x0 = np.zeros((1, 3, 4))
    x0[0, 0, 0] = np.nan
    w, _ = simulate_wind(filt, x0, np.zeros((1, 2, 3, 4)))
    assert np.all(np.isnan(w[0, :, :2]))


# ---- validation -------------------------------------------------------------------------------


def test_windparams_defaults():
    """Defaults: 10 km/h from the east, σ = 3.6 km/h, 20 m, V clamp 1 m/s, all floats."""
    p = WindParams()
    assert p == (pytest.approx(10 / 3.6), 90.0, 1.0, 20.0, 1.0)
    assert all(type(v) is float for v in WindParams(mean_speed_m_s=3, altitude_m=np.int64(7)))


@pytest.mark.parametrize("kwargs", [
    {"mean_speed_m_s": -0.1}, {"mean_speed_m_s": math.nan}, {"from_deg": math.inf},
    {"sigma_m_s": -1.0}, {"sigma_m_s": math.nan}, {"altitude_m": -1.0},
    {"altitude_m": 400.0}, {"altitude_m": math.nan}, {"min_airspeed_m_s": 0.0},
    {"mean_speed_m_s": "fast"},
])
def test_windparams_rejects_bad_values(kwargs):
    """Negative, NaN/inf, non-numeric or out-of-model values raise ParameterError."""
    with pytest.raises(ParameterError):
        WindParams(**kwargs)


@pytest.mark.parametrize(("args", "kwargs"), [
    ((-1.0, 90.0, 1.0, 20.0, 0.01), {}),
    ((np.array([1.0, np.nan]), 90.0, 1.0, 20.0, 0.01), {}),
    ((1.0, 90.0, np.array([1.0, -1.0]), 20.0, 0.01), {}),
    ((1.0, 90.0, 1.0, -5.0, 0.01), {}),
    ((1.0, 90.0, 1.0, 20.0, 0.0), {}),
    ((1.0, 90.0, 1.0, 20.0, 0.5), {}),
    ((np.ones(2), np.zeros(3), 1.0, 20.0, 0.01), {}),
    ((np.ones((2, 2)), 90.0, 1.0, 20.0, 0.01), {}),
    ((1.0, 90.0, 1.0, 20.0, 0.01), {"min_airspeed_m_s": 0.0}),
])
def test_design_rejects_bad_values(args, kwargs):
    """design_wind_filter raises ParameterError on bad values, dt or shapes."""
    with pytest.raises(ParameterError):
        design_wind_filter(*args, **kwargs)


def test_misuse_raises_parameter_error():
    """Wrong state/noise shapes, Generator count, component name or n raise ParameterError."""
    filt = design_wind_filter_from(WindParams(), 2, 0.01)
    with pytest.raises(ParameterError):
        simulate_wind(filt, np.zeros((1, 3, 4)), np.zeros((2, 5, 3, 4)))
    with pytest.raises(ParameterError):
        simulate_wind(filt, np.zeros((2, 3, 4)), np.zeros((2, 5, 3)))
    with pytest.raises(ParameterError):
        wind_initial_state(filt, _rngs(3))
    with pytest.raises(ParameterError):
        wind.von_karman_psd_spatial("x", 1.0, 1.0, 1.0)
    with pytest.raises(ParameterError):
        design_wind_filter_from(WindParams(), 0, 0.01)


def test_filter_matrices_are_modal():
    """design_wind_filter returns a diagonal Φ and a lower-triangular noise factor (the
    structure wind_step_t relies on) for a spread of winds, heights and steps."""
    for dt in (1 / 1000, 1 / 400, 1 / 50):
        f = wind.design_wind_filter(
            np.array([0.0, 1.4, 5.6, 12.0]), np.array([0.0, 90.0, 200.0, 359.0]),
            np.array([0.0, 0.5, 1.0, 2.0]), np.array([3.0, 10.0, 20.0, 100.0]), dt)
        eye = np.eye(4, dtype=bool)
        assert np.all(f.phi[..., ~eye] == 0.0)
        assert np.all(np.triu(f.chol, 1) == 0.0)
