"""The vehicle integrator (vehicle_models.dynamics) held to answers it did not produce: the
statically determinate equilibrium worked by hand, the eigenvalues of the linearised
vehicle-on-contact system, its steady harmonic response solved directly on the ten degrees
of freedom, the exact transfer function of the held-force spring track, and the vehicle's
momentum balance."""
import doctest

import numpy as np
import pytest
import scipy.linalg
from scipy.optimize import brentq

from vehicle_models import dynamics
from vehicle_models.contact import DEFAULT_C_H, hertz_stiffness, static_compression
from vehicle_models.dynamics import (ContactNotConverged, Motion, VehicleDynamics, linear_contact_forces,
                                     solve_contact)
from vehicle_models.irregularity import IrregularityError, RailIrregularity, harmonic, synthesize
from vehicle_models.vehicle import VehicleError, gravity_loads, load_vehicle, matrices, packaged_vehicles

G = 9.80665
NO_RAIL_MOTION = np.zeros(4)


@pytest.fixture(scope="module")
def loco():
    # The AEM-7: the most damped wheel-on-rail mode of the packaged vehicles (1.5 %), so
    # impacts ring down within a test's run.
    return load_vehicle("regional-locomotive")


def by_hand_equilibrium(v, rail, c_h=DEFAULT_C_H):
    """q in static equilibrium with the rail surface at `rail` (4,) under the wheels, from
    the statically determinate load path: each wheel carries a quarter of the car body,
    half a bogie and its wheelset, halved for the one rail; each stage of springs sags by
    its load over its stiffness."""
    wheel = G * (v.car_body_mass / 4 + v.bogie_mass / 2 + v.wheelset_mass) / 2
    z_w = np.asarray(rail, float) + (wheel / c_h) ** (2 / 3)
    primary = G * (v.car_body_mass / 4 + v.bogie_mass / 2) / v.primary_stiffness
    secondary = G * v.car_body_mass / 2 / v.secondary_stiffness
    lw, lb = v.axle_half_spacing, v.bogie_half_spacing
    bogie = [((z_w[0] + z_w[1]) / 2 + primary, (z_w[0] - z_w[1]) / (2 * lw)),
             ((z_w[2] + z_w[3]) / 2 + primary, (z_w[2] - z_w[3]) / (2 * lw))]
    body = ((bogie[0][0] + bogie[1][0]) / 2 + secondary, (bogie[0][0] - bogie[1][0]) / (2 * lb))
    return np.array([*body, *bogie[0], *bogie[1], *z_w]), np.full(4, wheel)


def contact_system(v, k_contact):
    """State matrix of the 10 DOFs with a spring k_contact (4,) under each wheel, i.e.
    2 k_contact under each wheelset."""
    m, c, k = matrices(v)
    k = k.copy()
    k[6:, 6:] += np.diag(2 * k_contact)
    return np.block([[np.zeros((10, 10)), np.eye(10)], [-np.linalg.solve(m, k), -np.linalg.solve(m, c)]])


def steady_state(v, k_contact, omega, r_hat):
    """Complex amplitudes (q_hat (10,), p_hat (4,)) of the steady response to a roughness
    r_hat (4,) per wheel under contact springs k_contact (4,) per wheel, possibly complex
    (a Hertz spring in series with the track): p = k (z_w - r), wheelset load -2 p."""
    m, c, k = matrices(v)
    b = np.zeros((10, 4))
    b[6:] = np.eye(4)
    dynamic = k + 2 * b @ np.diag(k_contact) @ b.T + 1j * omega * c - omega ** 2 * m
    q_hat = np.linalg.solve(dynamic, 2 * b @ (k_contact * r_hat))
    return q_hat, k_contact * (q_hat[6:] - r_hat)


def crossing_period(signal, dt):
    """Period from the zero crossings of a sampled signal, interpolated linearly."""
    s = np.flatnonzero(np.sign(signal[:-1]) != np.sign(signal[1:]))
    t = (s - signal[s] / (signal[s + 1] - signal[s])) * dt
    return 2 * (t[-1] - t[0]) / (len(t) - 1)


def test_the_docstring_examples_run():
    assert doctest.testmod(dynamics).failed == 0


# --- 1. static equilibrium on a rigid rail ---------------------------------------------------

@pytest.mark.parametrize("name", packaged_vehicles())
def test_on_a_rigid_smooth_rail_the_vehicle_stays_in_its_static_equilibrium(name):
    v = load_vehicle(name)
    dyn = VehicleDynamics(v, 1e-4, Motion(0.0, 60.0))
    expected, wheel = by_hand_equilibrium(v, NO_RAIL_MOTION)
    assert np.allclose(dyn.q, expected, rtol=1e-12, atol=1e-15)
    assert np.allclose(dyn.static_wheel_forces, wheel, rtol=1e-12)
    for _ in range(1000):
        held = dyn.step(NO_RAIL_MOTION)
    weight = v.total_mass * G
    assert abs(dyn.contact_force.sum() - weight / 2) <= 1e-9 * weight / 2
    assert abs(held.sum() - weight / 2) <= 1e-9 * weight / 2
    assert np.allclose(dyn.q, expected, rtol=1e-11, atol=1e-15)
    assert np.abs(dyn.qd).max() < 1e-12 and abs(dyn.car_body_acceleration) < 1e-9
    assert dyn.in_contact.all() and np.array_equal(dyn.rail_displacement, NO_RAIL_MOTION)


def test_equilibrium_on_an_uneven_rail_moves_the_wheels_not_the_wheel_forces(loco):
    rail = np.array([1.2e-3, 0.4e-3, -0.3e-3, 0.9e-3])
    dip = np.array([2e-4, -1e-4, 0.0, 3e-4])
    motion = Motion(5.0, 0.0)  # standing: the irregularity sits at fixed wheel positions
    x = 5.0 + loco.wheelset_offsets()[::-1]  # increasing, for np.interp
    dyn = VehicleDynamics(loco, 1e-4, motion, irregularity=lambda s: np.interp(s, x, dip[::-1]))
    dyn.equilibrate(rail)
    expected, wheel = by_hand_equilibrium(loco, rail + dip)
    assert np.allclose(dyn.q, expected, rtol=1e-12, atol=1e-15)
    assert np.allclose(dyn.contact_force, wheel, rtol=1e-12)
    assert np.allclose(dyn.compression, static_compression(wheel), rtol=1e-12)


# --- 2. free vibration against the linearised eigenvalues ------------------------------------

@pytest.mark.parametrize("mode", range(10))
def test_free_vibration_has_the_period_of_the_linearised_vehicle_on_its_contact_springs(loco, mode):
    v = loco
    k_h = hertz_stiffness(by_hand_equilibrium(v, NO_RAIL_MOTION)[1])
    eigenvalues, vectors = scipy.linalg.eig(contact_system(v, k_h))
    upper = np.flatnonzero(eigenvalues.imag > 0)
    j = upper[np.argsort(eigenvalues[upper].imag)][mode]
    lam, shape = eigenvalues[j], vectors[:10, j]
    period = 2 * np.pi / lam.imag
    # 100 steps per period of the wheel-on-rail modes (~200 Hz), 200 for the suspension ones.
    dt = period / (100 if mode >= 6 else 200)
    dof = int(np.argmax(np.abs(shape)))
    shape = shape / shape[dof] * 1e-7  # 0.1 um of the dominant DOF: linear
    dyn = VehicleDynamics(v, dt, Motion(0.0, 50.0))
    rest = dyn.q
    # The damped mode itself: q = Re(phi), qd = Re(lam phi) excites it alone.
    dyn.set_state(rest + shape.real, (lam * shape).real, NO_RAIL_MOTION)
    signal = [dyn.q[dof] - rest[dof]]
    for _ in range(int(5 * period / dt)):
        dyn.step(NO_RAIL_MOTION)
        signal.append(dyn.q[dof] - rest[dof])
    measured = crossing_period(np.array(signal), dt)
    assert measured == pytest.approx(period, rel=0.01)
    # Tighter: on a linear system the average-acceleration method is the trapezoidal rule,
    # which maps each eigenvalue to z = (1 + lam dt/2) / (1 - lam dt/2) per step exactly.
    trapezoidal = 2 * np.pi * dt / np.angle((1 + lam * dt / 2) / (1 - lam * dt / 2))
    # (The linear interpolation of the crossings errs by ~zeta (omega dt)^2 / 8: 1e-4 for
    # the bogie modes, damped at 47 %, 1e-5 for the wheel-on-rail ones.)
    assert measured == pytest.approx(trapezoidal, rel=2e-4 if mode < 6 else 3e-5)


# --- 3 and 4. harmonic roughness against the linear frequency-domain answer ------------------

SPEED, AMPLITUDE, X0 = 50.0, 1e-7, 3.0


def harmonic_run(v, f, dt, compliance, g_t_effective, window=0.1):
    """Run with the roughness AMPLITUDE cos(2 pi f x / SPEED), started on the linear steady
    state of a track with receptance g_t_effective (so no start transient), the track
    returning nothing from earlier steps (a rigid rail, or a spring that springs back
    within the step).  Returns the measured complex contact-force amplitudes (4,) over a
    whole number of periods and the roughness amplitudes r_hat (4,)."""
    omega, wavenumber = 2 * np.pi * f, 2 * np.pi * f / SPEED
    dyn = VehicleDynamics(v, dt, Motion(X0, SPEED), irregularity=lambda x: AMPLITUDE * np.cos(wavenumber * x),
                          compliance=compliance)
    wheel = by_hand_equilibrium(v, NO_RAIL_MOTION)[1]
    rest, _ = by_hand_equilibrium(v, compliance * wheel)
    r_hat = AMPLITUDE * np.exp(1j * wavenumber * (X0 + v.wheelset_offsets()))
    k_contact = 1 / (1 / hertz_stiffness(wheel) + g_t_effective)
    q_hat, p_hat = steady_state(v, k_contact, omega, r_hat)
    dyn.set_state(rest + q_hat.real, (1j * omega * q_hat).real, compliance * wheel + (g_t_effective * p_hat).real)
    per_period = round(1 / (f * dt))
    n = per_period * max(1, round(window * f))
    forces = np.empty((n, 4))
    for k in range(n):
        dyn.step(NO_RAIL_MOTION)
        forces[k] = dyn.contact_force
    t = (1 + np.arange(n)) * dt
    return 2 / n * ((forces - wheel) * np.exp(-1j * omega * t)[:, None]).sum(axis=0), r_hat


@pytest.mark.parametrize("f", [20.0, 50.0, 100.0])
def test_harmonic_roughness_on_a_rigid_rail_gives_the_linear_contact_forces(loco, f):
    omega = 2 * np.pi * f
    measured, r_hat = harmonic_run(loco, f, 1e-5, 0.0, 0.0)
    expected = linear_contact_forces(loco, np.zeros((1, 4, 4)), [omega], r_hat)[0]
    # The closed form against the ten DOFs solved directly with Hertz springs under them.
    k_h = hertz_stiffness(by_hand_equilibrium(loco, NO_RAIL_MOTION)[1])
    assert np.allclose(expected, steady_state(loco, k_h, omega, r_hat)[1], rtol=1e-9, atol=0)
    assert np.abs(measured - expected).max() <= 0.02 * np.abs(expected).max()


def test_a_massless_spring_track_settles_the_wheels_by_the_spring_deflection(loco):
    c = 1e-8  # m/N: 100 kN/mm under each wheel
    wheel = by_hand_equilibrium(loco, NO_RAIL_MOTION)[1]
    expected, _ = by_hand_equilibrium(loco, c * wheel)
    # Released from the rigid-rail equilibrium onto the spring, it sinks and settles.
    dyn = VehicleDynamics(loco, 2e-3, Motion(0.0, 30.0), compliance=c)
    for _ in range(4000):
        dyn.step(NO_RAIL_MOTION)
    assert np.allclose(dyn.q, expected, rtol=1e-5, atol=1e-15)  # pitch angles: 0 to rounding
    assert np.allclose(dyn.wheel_displacement, c * wheel + static_compression(wheel), rtol=1e-5, atol=0)
    assert np.allclose(dyn.rail_displacement, c * wheel, rtol=1e-5, atol=0)
    # Equilibrated on the deflected spring, it stays there.
    dyn = VehicleDynamics(loco, 1e-4, Motion(0.0, 30.0), compliance=c)
    dyn.equilibrate(c * wheel)
    assert np.allclose(dyn.q, expected, rtol=1e-12, atol=1e-15)
    for _ in range(500):
        held = dyn.step(NO_RAIL_MOTION)
    assert np.allclose(held, wheel, rtol=1e-10) and np.allclose(dyn.q, expected, rtol=1e-10, atol=1e-15)


def test_a_compliance_matrix_couples_the_wheels_through_its_cross_terms(loco):
    # Springs under the wheels plus a soft coupling between the two wheels of each bogie.
    compliance = 1e-8 * np.array([[1.0, 0.3, 0.0, 0.0], [0.3, 1.0, 0.05, 0.0],
                                  [0.0, 0.05, 1.0, 0.3], [0.0, 0.0, 0.3, 1.0]])
    wheel = by_hand_equilibrium(loco, NO_RAIL_MOTION)[1]
    expected, _ = by_hand_equilibrium(loco, compliance @ wheel)
    dyn = VehicleDynamics(loco, 2e-3, Motion(0.0, 30.0), compliance=compliance)
    for _ in range(4000):
        dyn.step(NO_RAIL_MOTION)
    assert np.allclose(dyn.q, expected, rtol=1e-5, atol=1e-15)
    assert np.allclose(dyn.rail_displacement, compliance @ wheel, rtol=1e-5, atol=0)
    assert np.array_equal(dyn.compliance, compliance)


@pytest.mark.parametrize("f", [20.0, 50.0, 100.0])
def test_harmonic_roughness_on_a_massless_spring_track_gives_the_linear_contact_forces(loco, f):
    c, dt, omega = 1e-8, 1e-5, 2 * np.pi * f
    # The held-force discretisation of the spring, u^{n+1} = c (P^n + P^{n+1}) / 2, has the
    # exact receptance c e^{-i omega dt/2} cos(omega dt/2): start on its steady state.
    discrete = c * np.exp(-0.5j * omega * dt) * np.cos(0.5 * omega * dt)
    measured, r_hat = harmonic_run(loco, f, dt, c, discrete)
    expected = linear_contact_forces(loco, c * np.eye(4)[None], [omega], r_hat)[0]
    rigid = linear_contact_forces(loco, np.zeros((1, 4, 4)), [omega], r_hat)[0]
    assert np.abs(expected - rigid).max() > 0.1 * np.abs(expected).max()  # the spring matters
    assert np.abs(measured - expected).max() <= 0.02 * np.abs(expected).max()
    # Against the discretised track the match is that of the vehicle's own integration.
    exact = linear_contact_forces(loco, discrete * np.eye(4)[None], [omega], r_hat)[0]
    assert np.abs(measured - exact).max() <= 2e-3 * np.abs(exact).max()


# --- 5. loss of contact ----------------------------------------------------------------------

@pytest.mark.parametrize("compliance", [0.0, 1e-9])
def test_a_deep_dip_throws_the_wheels_off_and_the_solver_recovers(loco, compliance):
    depth, length, start, speed, dt = 1e-3, 0.1, 10.0, 50.0, 1e-4

    def dip(x):  # a 1 mm deep, 0.1 m long cosine dip
        s = (x - start) / length
        return np.where((s > 0) & (s < 1), depth / 2 * (1 - np.cos(2 * np.pi * s)), 0.0)

    x0 = start - loco.wheelset_offsets()[0] - 0.5  # the leading wheel 0.5 m before the dip
    dyn = VehicleDynamics(loco, dt, Motion(x0, speed), irregularity=dip, compliance=compliance)
    wheel = dyn.static_wheel_forces
    dyn.equilibrate(compliance * wheel)
    m = np.diag(matrices(loco)[0])
    bounce = [0, 2, 4, 6, 7, 8, 9]
    momentum = m[bounce] @ dyn.qd[bounce]
    n = 8000
    forces, held, contact = np.empty((n, 4)), np.empty((n, 4)), np.empty((n, 4), bool)
    for k in range(n):
        held[k] = dyn.step(NO_RAIL_MOTION)
        forces[k], contact[k] = dyn.contact_force, dyn.in_contact
    airborne = forces == 0.0
    assert np.all(airborne.sum(axis=0) >= 10)  # every wheel flies for at least 1 ms
    assert np.array_equal(airborne, ~contact)
    assert np.all(forces.max(axis=0) > 2 * wheel)  # and lands hard
    assert np.all(forces >= 0)
    t = (1 + np.arange(n)) * dt
    assert t[airborne.any(axis=1)].max() < 0.4
    assert np.abs(forces[t > 0.75] / wheel - 1).max() < 0.01
    # Newmark's trapezoidal velocity update and the held force exchange the same impulse:
    # the vehicle's momentum changes by the weight's impulse less 2 dt sum F (two wheels).
    weight = gravity_loads(loco).sum()
    change = m[bounce] @ dyn.qd[bounce] - momentum
    assert change == pytest.approx(n * dt * weight - 2 * dt * held.sum(), abs=1e-9 * n * dt * weight)


def test_the_compiled_step_equals_the_numpy_step_through_loss_of_contact(loco):
    pytest.importorskip("numba")
    depth, length, start = 1e-3, 0.1, 10.0

    def dip(x):
        s = (x - start) / length
        return np.where((s > 0) & (s < 1), depth / 2 * (1 - np.cos(2 * np.pi * s)), 0.0)

    compliance = 1e-9 * (np.eye(4) + 0.1 * np.ones((4, 4)))  # coupled wheels
    x0 = start - loco.wheelset_offsets()[0] - 0.5
    runs = [VehicleDynamics(loco, 1e-4, Motion(x0, 50.0, 2.0), irregularity=dip, compliance=compliance,
                            compiled=c) for c in (True, False)]
    rail = 1e-5 * np.sin(np.arange(4))
    airborne = 0
    for k in range(3000):
        held = [dyn.step(rail + 2e-6 * np.sin(0.01 * k)) for dyn in runs]
        assert np.allclose(held[0], held[1], rtol=1e-9, atol=1e-6)
        airborne += int((runs[1].contact_force == 0).sum())
    for a, b in ((runs[0].q, runs[1].q), (runs[0].qd, runs[1].qd), (runs[0].qdd, runs[1].qdd),
                 (runs[0].rail_displacement, runs[1].rail_displacement)):
        assert np.allclose(a, b, rtol=1e-8, atol=1e-12 * np.abs(b).max())
    assert airborne > 10  # the run went through loss of contact


def test_the_compiled_step_evaluates_profile_and_roughness_as_numpy_does(loco):
    """The compiled step finds the wheels and the irregularity under them itself: an
    accelerating vehicle over a scaled FRA profile plus a short roughness, against the
    numpy step; past the profile's end it stops, and numpy names the position."""
    pytest.importorskip("numba")
    rail = RailIrregularity(synthesize(4, 200.0, 0.05, seed=3), scale=0.7, amplitude=2e-5, wavelength=0.08)
    x0 = 20.0
    runs = [VehicleDynamics(loco, 1e-4, Motion(x0, 40.0, 3.0), irregularity=rail, compliance=2e-10, compiled=c)
            for c in (True, False)]
    for dyn in runs:
        dyn.equilibrate(np.zeros(4))
    for k in range(2000):
        held = [dyn.step(np.full(4, 1e-6 * np.sin(0.003 * k))) for dyn in runs]
        assert np.allclose(held[0], held[1], rtol=1e-9)
    assert np.allclose(runs[0].wheel_positions(), runs[1].wheel_positions(), rtol=0, atol=1e-12)
    assert np.allclose(runs[0].irregularity_now(), rail.at(runs[1].wheel_positions()), rtol=1e-12, atol=1e-18)
    assert np.allclose(runs[0].q, runs[1].q, rtol=1e-8, atol=1e-12 * np.abs(runs[1].q).max())
    near_end = VehicleDynamics(loco, 1e-3, Motion(200.0 - loco.wheelset_offsets()[0] - 0.03, 40.0), irregularity=rail)
    assert not near_end.try_step(np.zeros(4))  # the leading wheel would pass x = 200 m
    with pytest.raises(IrregularityError, match=r"x = 200.01 m is outside the profile"):
        near_end.step(np.zeros(4))
    assert near_end.steps == 0


# --- the contact solver ----------------------------------------------------------------------

@pytest.mark.parametrize("seed", range(5))
def test_the_contact_solver_satisfies_hertz_and_compatibility_by_newton_and_by_the_fallback(seed):
    rng = np.random.default_rng(seed)
    basis = rng.standard_normal((4, 4))
    coupling = 10.0 ** rng.uniform(-12, -8) * (basis @ basis.T + 0.5 * np.eye(4))  # SPD, m/N
    a = rng.uniform(-5e-5, 3e-4, 4)
    solutions = [solve_contact(a, coupling, DEFAULT_C_H, 1e5, newton_iterations=k) for k in (None, 0)]
    # A force error e leaves a compatibility residual (1/k_H + coupling) e: allow e = 1e-7 N.
    allowed = 1e-7 * (1 / hertz_stiffness(1e5) + np.abs(coupling).sum(axis=1).max()) + 1e-15 * np.abs(a).max()
    for delta, p in solutions:
        assert np.allclose(p, DEFAULT_C_H * np.clip(delta, 0, None) ** 1.5, rtol=1e-14, atol=0)
        assert np.abs(delta + coupling @ p - a).max() <= allowed
        assert np.all(p >= 0)
    assert np.allclose(solutions[0][1], solutions[1][1], rtol=0, atol=1e-6)


@pytest.mark.parametrize("seed", range(5))
def test_the_compiled_newton_equals_the_numpy_newton(seed):
    pytest.importorskip("numba")
    rng = np.random.default_rng(100 + seed)
    basis = rng.standard_normal((4, 4))
    coupling = 10.0 ** rng.uniform(-12, -8) * (basis @ basis.T + 0.5 * np.eye(4))
    a = rng.uniform(-5e-5, 3e-4, 4)  # some wheels off the rail
    start = rng.uniform(0, 2e5, 4)
    compiled, plain = (solve_contact(a, coupling, DEFAULT_C_H, 1e5, start=start, compiled=c) for c in (True, False))
    assert np.allclose(compiled[0], plain[0], rtol=1e-12, atol=1e-20)
    assert np.allclose(compiled[1], plain[1], rtol=1e-12, atol=1e-9)


def test_uncoupled_wheels_get_the_independently_bracketed_root():
    coupling = np.diag([1e-10, 3e-9, 2e-8, 1e-9])
    a = np.array([2e-4, 1e-4, -1e-5, 5e-5])
    delta, p = solve_contact(a, coupling, DEFAULT_C_H, 1e5)
    def one_wheel(d, alpha, b):
        return d + alpha * DEFAULT_C_H * max(d, 0) ** 1.5 - b

    for i in range(4):
        root = brentq(one_wheel, -1e-3, 1e-3, args=(coupling[i, i], a[i]), xtol=1e-24, rtol=1e-15)
        assert delta[i] == pytest.approx(root, rel=1e-13, abs=1e-22)
    assert p[2] == 0.0 and delta[2] == -1e-5


def test_a_step_whose_contact_does_not_converge_names_its_time_and_changes_nothing(loco, monkeypatch):
    dyn = VehicleDynamics(loco, 1e-4, Motion(0.0, 50.0), t0=2.0,
                          irregularity=lambda x: 1e-5 * np.sin(x))
    for _ in range(3):
        dyn.step(NO_RAIL_MOTION)
    before = (dyn.time, dyn.q, dyn.contact_force)
    monkeypatch.setattr(dynamics, "NEWTON_ITERATIONS", 0)
    monkeypatch.setattr(dynamics, "FALLBACK_SWEEPS", 0)
    with pytest.raises(VehicleError, match=r"step from t = 2\.0003 s to 2\.0004 s: contact not converged"):
        dyn.step(NO_RAIL_MOTION)
    assert dyn.time == before[0] and np.array_equal(dyn.q, before[1])
    assert np.array_equal(dyn.contact_force, before[2])
    assert issubclass(ContactNotConverged, VehicleError)


# --- 6. motion -------------------------------------------------------------------------------

def test_wheels_follow_the_prescribed_motion(loco):
    x0, v0, acc, dt, t0 = 12.0, 30.0, 1.5, 1e-3, 0.25
    dyn = VehicleDynamics(loco, dt, Motion(x0, v0, acc), t0=t0)
    lb, lw = loco.bogie_half_spacing, loco.axle_half_spacing
    offsets = np.array([lb + lw, lb - lw, -lb + lw, -lb - lw])
    for _ in range(777):
        dyn.step(NO_RAIL_MOTION)
    t = t0 + 777 * dt
    assert dyn.time == t0 + 777 * dt and dyn.steps == 777
    assert np.allclose(dyn.wheel_positions(), x0 + v0 * t + acc * t ** 2 / 2 + offsets, rtol=0, atol=1e-12)
    assert np.allclose(dyn.wheel_positions(3.0), x0 + 3 * v0 + 4.5 * acc + offsets, rtol=0, atol=1e-12)
    assert Motion(x0, v0, acc).speed_at(2.0) == v0 + 2 * acc


def test_the_train_does_not_reverse(loco):
    braking = Motion(0.0, 10.0, -5.0)  # stops at t = 2 s
    assert braking.position(2.0) == 10.0 and braking.speed_at(2.0) == 0.0
    with pytest.raises(VehicleError, match=r"speed -5 m/s at t = 3 s: the train does not reverse"):
        braking.position(3.0)
    with pytest.raises(VehicleError, match=r"at t = 0 s"):
        VehicleDynamics(loco, 1e-3, Motion(0.0, -1.0))
    dyn = VehicleDynamics(loco, 0.5, braking, t0=1.0)
    dyn.step(NO_RAIL_MOTION)
    dyn.step(NO_RAIL_MOTION)  # reaches t = 2 s, standing
    with pytest.raises(VehicleError, match=r"t = 2\.5 s"):
        dyn.step(NO_RAIL_MOTION)
    assert dyn.time == 2.0
    with pytest.raises(VehicleError, match="speed = nan"):
        Motion(0.0, float("nan"))


# --- 7. input validation ---------------------------------------------------------------------

def test_bad_rail_displacements_are_refused_with_the_wheel_and_value(loco):
    dyn = VehicleDynamics(loco, 1e-4, Motion(0.0, 50.0))
    for bad, message in [([0.0, 0.0, float("nan"), 0.0], r"rail_free\[2\] = nan: .* wheel 3"),
                         ([0.0, float("inf"), 0.0, 0.0], r"rail_free\[1\] = inf"),
                         ([0.0, 0.0, 0.0], r"rail_free has shape \(3,\): must be 4 numbers"),
                         (np.zeros((4, 1)), r"rail_free has shape \(4, 1\)"),
                         ("abcd", r"rail_free = 'abcd': must be 4 numbers")]:
        with pytest.raises(ValueError, match=message):
            dyn.step(bad)
    assert dyn.time == 0.0
    with pytest.raises(ValueError, match=r"rail_displacement\[0\] = nan"):
        dyn.equilibrate([float("nan"), 0, 0, 0])


@pytest.mark.parametrize("kwargs,message", [
    (dict(dt=0.0), r"dt = 0.0: must be a finite number > 0"),
    (dict(dt=-1e-4), r"dt = -0.0001"),
    (dict(dt=float("inf")), r"dt = inf"),
    (dict(c_h=0.0), r"c_h = 0.0"),
    (dict(compliance=np.ones(3)), r"compliance has shape \(3,\)"),
    (dict(compliance=-1e-9), r"eigenvalue -1e-09 m/N < 0"),
    (dict(compliance=1e-9 * np.array([[1, 3, 0, 0], [3, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])),
     r"positive semidefinite"),
    (dict(irregularity=42), r"irregularity = 42: must be None"),
])
def test_bad_construction_is_refused(loco, kwargs, message):
    arguments = dict(vehicle=loco, dt=1e-4, motion=Motion(0.0, 50.0)) | kwargs
    with pytest.raises(VehicleError, match=message):
        VehicleDynamics(**arguments)


def test_warm_up_compiles_the_step_a_run_then_uses():
    """The vehicle FMU warms its compiled step up when it is instantiated: the step of a
    real vehicle must find it compiled for its argument types (array layouts included)."""
    pytest.importorskip("numba")
    from vehicle_models import compiled
    compiled.warm_up()
    before = len(compiled.travel.signatures)
    for irregularity in (None, RailIrregularity(harmonic(1e-4, 2.0, length=100.0), 0.5, 1e-6, 0.05)):
        dyn = VehicleDynamics(load_vehicle("acela-coach"), 1e-4, Motion(20.0, 40.0), irregularity=irregularity,
                              compliance=2e-10)
        dyn.equilibrate(np.zeros(4))
        assert dyn.try_step(np.zeros(4))  # taken by the compiled step
    assert len(compiled.travel.signatures) == before
