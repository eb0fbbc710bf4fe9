"""The track in the time domain: kernels and convolution against the frequency-domain
moving-load solution of the core (an independent method: Floquet closed form, eq. 3-19)."""
import numpy as np
import pytest

from cosim.studies import kernel_check
from fmu_track.convolution import Convolution, held_force_response
from fmu_track.kernel import build_kernel
from fmu_track.moving_load import moving_loads
from fmu_track.site import load_site

DT = 1e-4


@pytest.fixture(scope="module")
def track():
    return load_site("kingston-site1").track()


@pytest.fixture(scope="module")
def kernel(track):
    return build_kernel(track, DT, phases=8, reach=10.0)


def test_kernel_keeps_the_static_compliance_and_meets_the_tail_criterion(kernel, track):
    from fmu_track.track import greens
    assert np.allclose(kernel.tables["displacement"].sum(axis=2), kernel.static, rtol=0, atol=1e-20)
    g0 = greens(track, kernel.phases[3] + kernel.offsets[::7], [kernel.phases[3]], [0.0])[0, :, 0].real
    assert np.allclose(kernel.static[3, ::7], g0, rtol=1e-12)
    assert kernel.tail_fraction < 1e-5
    assert kernel.acausal_fraction < 1e-4
    assert np.allclose(kernel.tables["velocity"].sum(axis=2), 0.0, atol=1e-12)


def test_a_held_force_settles_on_the_static_deflection(kernel):
    conv = Convolution(kernel, 1)
    for _ in range(kernel.lags + 5):
        conv.push([1e5], [0.1])
    i = int(np.argmin(np.abs(kernel.offsets)))
    ref = 1e5 * ((1 - 0.1 / 0.07625 % 1) * kernel.static[1, i] + (0.1 / 0.07625 % 1) * kernel.static[2, i])
    assert abs(conv.response("displacement", [0.1])[0] / ref - 1) < 1e-9
    assert abs(conv.response("velocity", [0.1])[0]) < 1e-12


def test_critical_speed_of_the_test_track_is_near_130_m_per_s(track):
    peaks = [moving_loads(track, [0.0], [1e5], v).peak()["deflection"] for v in (100.0, 130.0, 170.0)]
    assert peaks[1] > peaks[0] and peaks[1] > peaks[2]


@pytest.mark.parametrize("speed", [30.0, 100.0, 130.0])
def test_constant_moving_load_matches_the_frequency_domain(kernel, track, speed):
    """Within 1 % in peak and history, up to the critical speed (130 m/s on this track)."""
    check = kernel_check(track, kernel, speed)
    assert abs(check.peak_difference) < 0.01
    assert check.largest_difference < 0.01


def test_two_axles_of_a_bogie_match_the_frequency_domain(kernel, track):
    speed, axle = 60.0, 2.849
    steps = 2 * kernel.lags + int(2 * track.spacing / (speed * DT))
    t, u = held_force_response(kernel, lambda t: np.array([speed * t, speed * t - axle]), [1e5, 8e4], steps)
    steady = slice(kernel.lags, None)
    ref = moving_loads(track, [0.0, axle], [1e5, 8e4], speed)
    for j, lag in enumerate((0.0, axle)):
        want = ref.at(speed * t[steady] - lag, t[steady])
        assert np.abs(u[steady, j] - want).max() < 0.01 * want.max()


def test_slow_speed_ramp_follows_the_frequency_domain_at_the_instantaneous_speed(kernel, track):
    """A train accelerating at 8 m/s^2 from 20 m/s: over the kernel memory its speed
    changes by 0.4 m/s, so the deflection is the steady one at the current speed."""
    v0, a = 20.0, 8.0
    steps = int(round(3.0 / DT))
    t, u = held_force_response(kernel, lambda t: np.array([v0 * t + a * t**2 / 2]), [1e5], steps)
    for v in (30.0, 40.0):
        n = int(round((v - v0) / a / DT))
        window = slice(n - int(track.spacing / (v * DT)), n)
        x = v0 * t[window] + a * t[window] ** 2 / 2
        ref = moving_loads(track, [0.0], [1e5], v)
        # The steady solution at speed v, sampled at the same places in the bay.
        want = ref.at(x, x / v)
        assert np.abs(u[window, 0] - want).max() < 0.01 * want.max()


@pytest.mark.slow
def test_kernels_of_the_soft_2p5d_section_meet_the_tail_criterion_and_follow_the_moving_load():
    """Kingston site 1 over its swamp (2.5D section, local level), with the causal
    counterpart of its hysteretic damping (the default): within 1 % as a causal track.
    (With the hysteretic loss the kernels dropped a precursor of 3.5e-4 of their energy
    and landed 1.5 to 2.2 % high, docs/site-format.md.)"""
    import dataclasses

    site = load_site("kingston-site1-fem25d").track()
    sub = dataclasses.replace(site.support.subgrade, coupled=False)
    track = dataclasses.replace(site, support=dataclasses.replace(site.support, subgrade=sub))
    dt = 1e-3
    kernel = build_kernel(track, dt, phases=8, reach=20.0)
    assert kernel.tail_fraction < 1e-5
    assert kernel.acausal_fraction < 3e-4
    assert np.allclose(kernel.tables["displacement"].sum(axis=2), kernel.static, rtol=0, atol=1e-20)
    assert kernel.memory > 0.1  # the soft ground remembers a load far longer than the ballast
    for speed in (30.0, 60.0, 80.0):
        assert kernel_check(track, kernel, speed).largest_difference < 0.01, speed
    # The same section with its hysteretic loss as it is: the precursor the kernels drop
    # is what puts it off.
    sub = dataclasses.replace(sub, causal=False)
    track = dataclasses.replace(track, support=dataclasses.replace(track.support, subgrade=sub))
    kernel = build_kernel(track, dt, phases=8, reach=20.0)
    assert kernel.acausal_fraction > 3e-4
    assert kernel_check(track, kernel, 30.0).largest_difference > 0.012

