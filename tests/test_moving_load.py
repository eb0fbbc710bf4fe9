"""Moving constant loads on the periodic track against closed forms and an independent route."""
from dataclasses import replace

import numpy as np
import pytest
from closed_forms import critical_speed, moving_load_deflection, winkler_static
from conftest import EI_UIC60

from fmu_track.fourier import spatial_transform
from fmu_track.moving_load import moving_loads, unit_load_spectrum
from fmu_track.site import load_site
from fmu_track.talbot import MPH, dynamic_factor, talbot_deflection
from fmu_track.track import greens

K_FOUNDATION = 4e7
MASS = 60.0


@pytest.mark.parametrize("zeta", [0.05, 0.1])
@pytest.mark.parametrize("ratio", [0.5, 0.8, 0.9])
def test_dynamic_amplification_matches_the_residue_solution(dense, zeta, ratio):
    c = 2 * zeta * np.sqrt(K_FOUNDATION * MASS)
    v = ratio * critical_speed(EI_UIC60, MASS, K_FOUNDATION)
    s = np.linspace(-20, 20, 40001)
    expected = moving_load_deflection(EI_UIC60, MASS, K_FOUNDATION, c, v, s).max() / winkler_static(EI_UIC60, K_FOUNDATION)
    result = moving_loads(dense(K_FOUNDATION, c, spacing=0.05), [0.0], [1.0], v, bay_points=2)
    got = result.peak()["deflection"] / winkler_static(EI_UIC60, K_FOUNDATION)
    assert abs(got / expected - 1) < 0.01
    assert expected > 1.1  # the check is made where dynamics matter


@pytest.mark.parametrize("f", [0.0, 3.0, 31.0, 140.0])
def test_floquet_solution_equals_the_integral_of_the_greens_function(f):
    # u(x, omega) = (1/v) int G(x, x_s; omega) e^{-i omega x_s / v} dx_s: the load is at
    # x_s at time x_s / v.  G comes from the dynamic-stiffness route, by reciprocity as
    # the deflection line of a load at x.
    track = load_site("kingston-site1").track()
    v, x = 40.0, 0.17
    w = 2 * np.pi * f
    xs = np.linspace(-45, 45, 18001)
    line = greens(track, xs, [x], [w])[0, :, 0]
    expected = spatial_transform(xs, line, np.array([-w / v]))[0] / v
    got = unit_load_spectrum(track, [x], np.array([w]), v)[0, 0]
    assert abs(got - expected) < 1e-4 * abs(expected)


def test_slow_train_gives_the_static_superposition():
    site = load_site("kingston-site1")
    track = site.track()
    axles = np.array([0.0, 2.5, 9.0, 11.5])
    loads = np.array([1e5, 1.1e5, 0.9e5, 1e5])
    result = moving_loads(track, axles, loads, 1.0, bay_points=8)
    # Deflection under axle 1 when it stands on support 20 (x = 20 d).
    d = track.spacing
    t = (20 * d + axles[1]) / 1.0
    under = result.at(np.array([20 * d]), np.array([t]))[0]
    static = greens(track, [20 * d], 20 * d + axles[1] - axles, [0.0])[0, 0, :].real @ loads
    assert abs(under / static - 1) < 1e-3


def test_time_runs_forward_with_the_train():
    # A load moving toward +x reaches x = 10 m at t = 10 / v, not before: the sign of the
    # Fourier conventions end to end.
    track = load_site("kingston-site1").track()
    v = 30.0
    result = moving_loads(track, [0.0], [1e5], v)
    x = 10 * track.spacing
    history = result.fixed_point(x)
    assert abs(result.time[np.argmax(history)] - x / v) < 0.3 / v


def test_sleeper_passing_frequency_appears_under_the_load():
    track = load_site("textbook").track()
    v = 50.0
    result = moving_loads(track, [0.0], [1e5], v)
    keep = np.abs(v * result.time) < 15  # while the load crosses 50 supports
    under = result.under_axle(0)[keep]
    spectrum = np.abs(np.fft.rfft((under - under.mean()) * np.hanning(under.size)))
    freqs = np.fft.rfftfreq(under.size, result.time[1] - result.time[0])
    band = freqs > 0.3 * v / track.spacing
    f_peak = freqs[band][np.argmax(spectrum[band])]
    assert abs(f_peak / (v / track.spacing) - 1) < 0.03
    # and it is a real modulation: the deflection varies along a bay
    assert np.ptp(under) > 1e-3 * under.mean()


def test_fixed_point_history_is_periodic_in_the_bay():
    track = load_site("kingston-site1").track()
    result = moving_loads(track, [0.0, 3.0], [1e5, 1e5], 60.0)
    d, v = track.spacing, 60.0
    h0 = result.fixed_point(0.2)
    h1 = result.fixed_point(0.2 + 4 * d)
    shifted = np.interp(result.time - 4 * d / v, result.time, h0)
    inside = (result.time > result.time[0] + 4 * d / v)
    assert np.allclose(h1[inside], shifted[inside], atol=1e-3 * h0.max())


def test_non_periodic_track_is_refused():
    track = load_site("kingston-site1").track()
    bad = replace(track, overrides={5: replace(track.support, ballast_stiffness=7e3)})
    with pytest.raises(ValueError, match="periodic track"):
        moving_loads(bad, [0.0], [1.0], 30.0)


def test_talbot_factor_and_single_wheel_formula():
    assert dynamic_factor(5 * MPH) == 1.0
    assert abs(dynamic_factor(105 * MPH) - 2.0) < 1e-12
    ei, u, p = 6.384e6, 2.6e7, 1.1e5
    y = talbot_deflection(ei, u, [0.0], [p], 5 * MPH)
    assert abs(y - p / (64 * ei * u**3) ** 0.25) < 1e-12
    # A second wheel far away changes nothing; one at 1 m adds its influence ordinate.
    assert abs(talbot_deflection(ei, u, [0.0, 100.0], [p, p], 5 * MPH) - y) < 1e-12
    beta = (u / (4 * ei)) ** 0.25
    two = talbot_deflection(ei, u, [0.0, 1.0], [p, p], 5 * MPH)
    assert abs(two - y * (1 + np.exp(-beta) * (np.cos(beta) + np.sin(beta)))) < 1e-12


def test_the_sleeper_follows_its_rail_seat_as_the_support_chain_does():
    """The sleeper history of the moving-load solution against the support chain's own
    equations of motion (pad, sleeper, ballast, ballast mass on the subgrade spring),
    integrated in time under the history of the rail seat: an independent route from the
    rail to the tie, where the Kingston accelerometers were."""
    from scipy.integrate import solve_ivp
    from scipy.interpolate import CubicSpline

    site = load_site("kingston-site1")
    s = site.support
    speed = 50.0
    result = moving_loads(site.track(), [0.0, 2.849], [1.1e5, 1.1e5], speed)
    rail = CubicSpline(result.time, result.deflection[0])
    velocity = rail.derivative()
    ks, cs = s.subgrade.stiffness, s.subgrade.damping

    def chain(t, y):
        us, ub, vs, vb = y
        pad = s.pad_stiffness * (rail(t) - us) + s.pad_damping * (velocity(t) - vs)
        ballast = s.ballast_stiffness * (us - ub) + s.ballast_damping * (vs - vb)
        return [vs, vb, (pad - ballast) / s.sleeper_mass, (ballast - ks * ub - cs * vb) / s.ballast_mass]

    sol = solve_ivp(chain, (result.time[0], result.time[-1]), [0.0] * 4, t_eval=result.time, method="Radau",
                    rtol=1e-9, atol=1e-15, max_step=(result.time[1] - result.time[0]) * 4)
    peak = result.sleeper.max()
    assert np.abs(sol.y[0] - result.sleeper).max() < 1e-4 * peak
    # The pad's compression under the bogie, which the rail's deflection includes and the tie's does not.
    assert 0.05 < 1 - peak / result.deflection[0].max() < 0.3
    assert abs(result.sleeper_peak() / peak - 1) < 1e-3


def test_a_slow_train_compresses_the_pad_by_the_support_force():
    """Quasi-static: the sleeper is the rail seat less the pad's compression, the support
    force over the pad stiffness, with the support force k_support u (springs in series)."""
    site = load_site("kingston-site1")
    s = site.support
    result = moving_loads(site.track(), [0.0], [1e5], 2.0)
    rail = result.deflection[0]
    expected = rail * (1 - s.static_stiffness() / s.pad_stiffness)
    assert np.abs(result.sleeper - expected).max() < 2e-3 * expected.max()
