"""The coupled vehicle-track time stepping under a harmonic rail roughness against the
frequency-domain answer P = -(G_V + G_T + 1/k_H)^-1 r (dissertation eq. 3-30, linearised
contact; minus sign because r is positive downward here).  G_T comes from the exact
frequency-domain Green's function of the core, G_V from the vehicle's receptance: neither
is what the time stepping uses."""
import numpy as np
import pytest

from cosim.fmu_build import track_kernel
from fmu_track.convolution import Convolution
from fmu_track.site import load_site
from fmu_track.track import greens
from vehicle_models.dynamics import Motion, VehicleDynamics, linear_contact_forces
from vehicle_models.vehicle import load_vehicle

DT = 1e-4
# The wheels creep at 1 mm/s: the sleeper bay under them does not change, while a spatial
# harmonic of wavelength v / f gives exactly the roughness r(t) = a cos(2 pi f t + phase).
CREEP = 1e-3
# Roughness amplitude (m): below 40 Hz the wheel follows the rail and the force per metre
# of roughness falls as f^2, so the amplitude grows to keep the force well above the
# residue of the start; the dynamic force stays under 0.1 % of the static load.
def amplitude(f):
    return 2e-7 * max(1.0, (40.0 / f) ** 2)


@pytest.fixture(scope="module")
def setup():
    site = load_site("kingston-site1")
    kernel, _ = track_kernel(site, DT, False)
    return site.track(), kernel, load_vehicle("acela-power-car")


def contact_force_amplitudes(track, kernel, vehicle, f, settle=1.0, window=1.0):
    wavelength = CREEP / f
    x0 = 20.0

    def roughness(x):
        # Raised in over the first 0.3 s so the car body is hardly set swinging.
        t = (x[0] - (x0 + vehicle.wheelset_offsets()[0])) / CREEP
        ramp = 0.5 - 0.5 * np.cos(np.pi * min(max(t / 0.3, 0.0), 1.0))
        return amplitude(f) * ramp * np.cos(2 * np.pi * x / wavelength)

    dyn = VehicleDynamics(vehicle, DT, Motion(x0, CREEP), irregularity=roughness,
                          compliance=kernel.instantaneous_compliance)
    conv = Convolution(kernel, 4)
    x = dyn.wheel_positions()
    for _ in range(kernel.tables["displacement"].shape[2]):
        conv.push(dyn.static_wheel_forces, x)
    # At rest under the static loads: the free displacement plus their response within a step.
    dyn.equilibrate(conv.response("displacement", x, ahead=1) + kernel.instantaneous_compliance * dyn.static_wheel_forces)
    steps = int(round((settle + window) / DT))
    p = np.empty((steps, 4))
    for n in range(steps):
        force = dyn.step(conv.response("displacement", x, ahead=1))
        x = dyn.wheel_positions()
        conv.push(force, x)
        p[n] = dyn.contact_force
    t = (np.arange(steps) + 1) * DT
    last = slice(int(round(settle / DT)), None)
    # Lock-in over whole periods, e^{+i omega t} convention: p(t) = Re(P e^{i omega t}).
    detrended = p[last] - p[last].mean(axis=0)
    force = 2 * (detrended * np.exp(-2j * np.pi * f * t[last])[:, None]).mean(axis=0)
    phases = 2 * np.pi * (x0 + vehicle.wheelset_offsets()) / wavelength
    return force, amplitude(f) * np.exp(1j * phases)


@pytest.mark.parametrize("f", [20.0, 80.0])
def test_contact_force_under_harmonic_roughness_matches_eq_3_30(setup, f):
    track, kernel, vehicle = setup
    got, roughness = contact_force_amplitudes(track, kernel, vehicle, f)
    x = 20.0 + vehicle.wheelset_offsets()
    omega = np.array([2 * np.pi * f])
    g_t = greens(track, x, x, omega)
    want = linear_contact_forces(vehicle, g_t, omega, roughness)[0]
    assert np.abs(got - want).max() < 0.02 * np.abs(want).max()


@pytest.mark.slow
@pytest.mark.parametrize("f", [5.0, 40.0, 120.0, 200.0])
def test_contact_force_under_harmonic_roughness_matches_eq_3_30_over_the_band(setup, f):
    test_contact_force_under_harmonic_roughness_matches_eq_3_30(setup, f)

