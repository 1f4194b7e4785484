"""Wind: parsing, steady wind direction, Dryden statistics (sigma, correlation length) of a
long series, exact discretisation, hover floor, 1 - cos gusts, determinism across paths."""
from __future__ import annotations

import math

import numpy as np
import pytest

from sim_bridge.plant import wind as W
from sim_bridge.plant.rng import STREAM_WIND, NormalBank

V_AIR = 10.0          # m/s relative to the mean wind
H = 50.0              # m
DT = 0.1              # s (the discretisation is exact for any step)


def series(params: W.WindParams, n: int, steps: int, seed: int = 1, z: float = H,
           ground_speed_e: float = None, dt_usec: int = 100_000) -> np.ndarray:
    """(steps, n, 3) wind of n vehicles flying east through the air at V_AIR."""
    c, g = W.coefficients(params), W.gust_rows(params)
    bank = NormalBank(seed, n, STREAM_WIND, W.N_TURB * (steps + 1))
    st = np.zeros((n, W.NWS))
    W.winds_init(c, st, bank.buf, bank.cur)
    vel = np.zeros((n, 3))
    vel[:, 0] = c[W.WC_MEAN_E] + V_AIR if ground_speed_e is None else ground_speed_e
    vel[:, 1] = c[W.WC_MEAN_N]
    rec = np.zeros((steps, n, 3))
    W.winds_record(0, dt_usec, np.full(n, z), vel, c, g, st, bank.buf, bank.cur, rec)
    return rec


def rho(x: np.ndarray, lag: int) -> float:
    """Normalised autocorrelation at lag (zero mean known), over axis 0, pooled."""
    return float(np.mean(x[lag:] * x[:-lag]) / np.mean(x * x))


def length_from_second_order(r: float, xi: float) -> float:
    """L such that (1 - xi/(2L)) e^(-xi/L) = r (Dryden v, w correlation), by bisection."""
    lo, hi = xi / 20, xi * 20
    for _ in range(100):
        mid = math.sqrt(lo * hi)
        if (1 - xi / (2 * mid)) * math.exp(-xi / mid) > r:
            hi = mid
        else:
            lo = mid
    return mid


def test_parsing_and_errors_name_the_value():
    assert W.parse_wind("5@270") == (5.0, 270.0)
    assert W.parse_wind(" 0@0 ") == (0.0, 0.0)
    for bad, word in (("nan@270", "nan"), ("-1@90", "-1"), ("5@", "5@"), ("abc", "abc"),
                      ("5@400", "400"), ("5@inf", "inf")):
        with pytest.raises(ValueError, match=word):
            W.parse_wind(bad)
    assert W.parse_turbulence("Moderate") == "moderate"
    with pytest.raises(ValueError, match="extreme"):
        W.parse_turbulence("extreme")
    with pytest.raises(ValueError, match="gale"):
        W.WindParams(turbulence="gale")
    with pytest.raises(ValueError, match="-2"):
        W.WindParams(speed_mps=-2.0)
    g = W.parse_gust("4@270:2:10")
    assert (g.amplitude_mps, g.from_deg, g.duration_s, g.onset_s) == (4.0, 270.0, 2.0, 10.0)
    with pytest.raises(ValueError, match="4@270:2"):
        W.parse_gust("4@270:2")
    with pytest.raises(ValueError, match="duration"):
        W.parse_gust("4@270:0:10")


def test_steady_wind_blows_from_its_direction():
    w = W.Wind(W.WindParams(5.0, 270.0))                      # a westerly blows east
    assert w.step(0, 0.002, 10.0, (0, 0, 0)) == pytest.approx([5.0, 0.0, 0.0], abs=1e-12)
    w = W.Wind(W.WindParams(3.0, 0.0))                        # a northerly blows south
    assert w.step(0, 0.002, 10.0, (0, 0, 0)) == pytest.approx([0.0, -3.0, 0.0], abs=1e-12)


def test_low_altitude_scales_follow_mil_f_8785c():
    sw = 0.1 * 30 * W.KT                                      # moderate
    s_u, s_w, l_u, l_w = W.dryden_scales(H, sw)
    h = H / W.FT
    assert s_w == sw and l_w == pytest.approx(H)
    assert s_u == pytest.approx(sw / (0.177 + 0.000823 * h) ** 0.4)
    assert l_u == pytest.approx(h / (0.177 + 0.000823 * h) ** 1.2 * W.FT)
    assert W.dryden_scales(0.0, sw) == W.dryden_scales(10 * W.FT, sw)        # floor 10 ft
    assert W.dryden_scales(1e4, sw) == W.dryden_scales(1000 * W.FT, sw)      # ceiling 1000 ft


@pytest.mark.parametrize("r", [1e-7, 1e-5, 2e-4, 0.01, 0.3, 0.999, 1.0, 2.5, 40.0])
def test_discretisation_keeps_the_stationary_covariance_exactly(r):
    p11, p12, p21, p22, l11, l21, l22 = W.dryden2(r)
    phi = np.array([[p11, p12], [p21, p22]])
    chol = np.array([[l11, 0.0], [l21, l22]])
    assert np.allclose(phi @ phi.T + chol @ chol.T, np.eye(2), atol=1e-15, rtol=0)
    assert l11 > 0 and l22 > 0


def test_dryden_sigma_and_correlation_length_of_a_long_series():
    """50 vehicles x 2000 s at 10 m/s airspeed, 50 m, moderate: sigma within 5 %, L within 10 %."""
    p = W.WindParams(5.0, 270.0, "moderate")
    rec = series(p, 50, 20_000)
    s_uv, s_w, l_uv, l_w = W.dryden_scales(H, W.coefficients(p)[W.WC_SIGMA_W])
    u, v, w = rec[:, :, 0] - 5.0, rec[:, :, 1], rec[:, :, 2]     # wind along east: u east, v north
    for comp, sigma in ((u, s_uv), (v, s_uv), (w, s_w)):
        assert math.sqrt(np.mean(comp * comp)) == pytest.approx(sigma, rel=0.05)
    lag_uv, lag_w = round(l_uv / V_AIR / DT), round(l_w / V_AIR / DT)
    l_u_est = V_AIR * DT * lag_uv / -math.log(rho(u, lag_uv))   # e^(-xi/L)
    assert l_u_est == pytest.approx(l_uv, rel=0.10)
    assert length_from_second_order(rho(v, lag_uv), V_AIR * DT * lag_uv) == pytest.approx(l_uv, rel=0.10)
    assert length_from_second_order(rho(w, lag_w), V_AIR * DT * lag_w) == pytest.approx(l_w, rel=0.10)
    assert abs(np.mean(u * w)) < 0.05 * s_uv * s_w                 # independent components


def test_hover_uses_the_airspeed_floor_and_stays_finite():
    p = W.WindParams(0.0, 0.0, "light", min_airspeed_mps=1.0)
    rec = series(p, 4, 3000, z=0.0, ground_speed_e=0.0, dt_usec=2000)
    assert np.all(np.isfinite(rec)) and np.std(rec[:, :, 2]) > 0
    d = np.diff(rec[:, :, 2], axis=0)                # w at L = 10 ft, V = 1 m/s: T = 3 s
    assert np.std(d) < 0.1 * np.std(rec[:, :, 2])


def test_gust_is_a_full_one_minus_cosine_pulse():
    p = W.WindParams(gusts=(W.Gust(4.0, 270.0, 2.0, 10.0, up_mps=-1.0),))
    w = W.Wind(p)
    at = {t: w.step(int(t * 1e6), 0.01, 20.0, (0, 0, 0)) for t in (9.99, 10.0, 10.5, 11.0, 11.5, 12.0, 12.01)}
    assert at[9.99] == pytest.approx([0, 0, 0]) and at[12.01] == pytest.approx([0, 0, 0])
    assert at[11.0] == pytest.approx([4.0, 0.0, -1.0], abs=1e-12)
    assert at[10.5] == pytest.approx([2.0, 0.0, -0.5], abs=1e-12)
    assert at[10.0] == pytest.approx([0, 0, 0], abs=1e-12)


def test_same_seed_same_series_and_batch_equals_wrapper_bit_for_bit():
    p = W.WindParams(4.0, 135.0, "severe", gusts=(W.Gust(3.0, 90.0, 1.0, 0.5),))
    n, vehicle, steps, dt_us = 4, 2, 800, 2000
    batch = series(p, n, steps, seed=21, ground_speed_e=3.0, dt_usec=dt_us)
    again = series(p, n, steps, seed=21, ground_speed_e=3.0, dt_usec=dt_us)
    other = series(p, n, steps, seed=22, ground_speed_e=3.0, dt_usec=dt_us)
    assert np.array_equal(batch, again) and not np.array_equal(batch, other)
    w = W.Wind(p, seed=21, vehicle=vehicle)
    c = W.coefficients(p)
    vel = (3.0, c[W.WC_MEAN_N], 0.0)
    one = np.array([w.step((k + 1) * dt_us, dt_us * 1e-6, H, vel) for k in range(steps)])
    assert np.array_equal(one, batch[:, vehicle])


def test_turbulence_off_draws_nothing():
    w = W.Wind(W.WindParams(2.0, 90.0))
    for k in range(10):
        w.step(k * 2000, 0.002, 5.0, (0, 0, 0))
    assert w.bank.cur[0] == 0
    with pytest.raises(ValueError, match="dt"):
        w.step(0, 0.0, 5.0, (0, 0, 0))
