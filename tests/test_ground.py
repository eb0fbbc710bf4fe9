"""The ground around moving loads: the 2.5D section in the frame of the loads against the
analytic half-space and Newmark's stress under a loaded rectangle."""
import numpy as np
import pytest
from closed_forms import halfspace_surface_vertical, newmark_rectangle_stress

from fmu_track.fem25d.material import Soil
from fmu_track.fem25d.mesh import Layer, MeshSpec, build_mesh
from fmu_track.fem25d.model import assemble
from fmu_track.fem25d.moving import snapshot_weights, solve_grid, solve_moving
from fmu_track.fem25d.section import Section
from fmu_track.ground import GroundPassage

CS, RHO, NU, BETA = 150.0, 2000.0, 1 / 3, 0.03
G = RHO * CS**2
SOIL = Soil(2 * G * (1 + NU), NU, RHO, BETA)
HALF_LENGTH, WIDTH = 1.31, 0.6  # the loaded footprint: 2 x 1.31 m across, 0.6 m along
C_R = 0.9325 * CS  # Rayleigh speed for nu = 1/3


@pytest.fixture(scope="module")
def section():
    # As the half-space of test_fem25d: 40 m x 20 m at 6 elements per shear wavelength at
    # 40 Hz, then 40 m of absorbing layers.
    spec = MeshSpec(half_width=40, depth=20, max_frequency=40, elements_per_wavelength=6,
                    absorbing_thickness=40, fine_width=40, growth=1.08, max_size=3, absorbing_damping=0.6)
    return Section.of(assemble(build_mesh([Layer(0, 20, SOIL)], HALF_LENGTH, spec)))


def _footprint(xi):
    return np.sinc(xi * WIDTH / (2 * np.pi)) + 0j


def test_moving_load_surface_field_matches_the_analytic_halfspace(section):
    # 1 N under each rail moving at half the Rayleigh speed.  Both sides keep the same band
    # of wavenumbers, 0.3 to 3 rad/m: below it the section's finite depth and absorbing
    # layers stand for the half-space only roughly (waves longer than the layers), above
    # it the frequency xi v passes the mesh's 40 Hz.
    v, lo, hi = 0.5 * C_R, 0.3, 3.0
    xi = solve_grid(hi, per_decade=25)
    solution = solve_moving(section, v, xi, executor=None)
    band = lambda k: np.where(k >= lo, _footprint(k), 0.0)  # noqa: E731
    x = np.array([-5.0, 0.0, 5.0])
    weights = snapshot_weights(xi, band, x, period=2000.0)
    mesh = section.mesh
    top = mesh.exposed_top()
    got = (weights @ solution.displacements[:, 3 * top + 2]).real
    kx = np.linspace(lo, hi, 2701)
    eta = np.concatenate([np.geomspace(1e-7, 1e-2, 300), np.linspace(1e-2, 30, 6000)[1:]])
    kk, ee = np.meshgrid(kx, eta, indexing="ij")
    kernel = halfspace_surface_vertical(np.hypot(kk, ee), kk * v, G, RHO, NU, BETA)
    lateral = 2 * np.sinc(ee * HALF_LENGTH / np.pi)  # 1 N on each half of the footprint
    for y in (4.0, 8.0):
        # Even in eta: both sides of the centreline.
        inner = np.trapezoid(kernel * lateral * np.cos(ee * y), eta, axis=1) / np.pi
        expected = np.array([np.trapezoid(inner * band(kx) * np.exp(-1j * kx * s), kx).real / np.pi for s in x])
        fe = np.array([np.interp(y, mesh.nodes[top, 0], row) for row in got])
        assert np.allclose(fe, expected, rtol=0.03), (y, fe, expected)


def test_stress_under_a_slow_load_matches_newmark():
    # Almost static (1 mm/s): the vertical stress below the centre of the loaded
    # rectangle against Newmark's (1935) integration of Boussinesq, 2 N in all.  Stresses
    # need a finer mesh than displacements: 0.31 m near the load (at 0.62 m the error at
    # 2 m depth is 5.4 %); a static field needs no wide absorbing layers.
    spec = MeshSpec(half_width=20, depth=20, max_frequency=40, elements_per_wavelength=12, absorbing_thickness=20,
                    fine_width=6, fine_depth=8, growth=1.15, max_size=3)
    section = Section.of(assemble(build_mesh([Layer(0, 20, SOIL)], HALF_LENGTH, spec)))
    xi = solve_grid(10.0, per_decade=15)
    solution = solve_moving(section, 1e-3, xi, executor=None)
    weights = snapshot_weights(xi, _footprint, np.array([0.0]), period=2000.0)
    compression = -(weights @ solution.stresses[:, :, 2]).real[0]
    centres = section.mesh.nodes[section.mesh.elements].mean(axis=1)
    pressure = 2.0 / (2 * HALF_LENGTH * WIDTH)
    for depth in (1.0, 2.0, 3.0, 5.0):
        e = int(np.argmin(centres[:, 0] ** 2 + (centres[:, 1] - depth) ** 2))
        y, z = centres[e]
        expected = newmark_rectangle_stress(pressure, (-HALF_LENGTH - y, HALF_LENGTH - y), (-WIDTH / 2, WIDTH / 2), z)
        assert abs(compression[e] / expected - 1) < 0.03, (depth, compression[e], expected)


def _passage(front, x, y, speed):
    n = np.zeros((x.size, 1))
    return GroundPassage(speed, x, y, np.zeros_like(y), front, front, np.zeros((1, 2)), n, 0.0, np.zeros(1))


def test_arrival_times_and_the_cone_they_imply():
    from cosim.ground_studies import summarise

    # A front that trails the axle by y * slope, as waves at 20 m/s from a load at 50 m/s.
    v, c, width = 50.0, 20.0, 3.0
    slope = np.sqrt(1 / c**2 - 1 / v**2)
    x = np.arange(-200.0, 60.0, 0.25)
    y = np.linspace(2.0, 35.0, 34)
    front = np.exp(-(((x[:, None] + v * slope * y[None, :]) / width) ** 2))
    passage = _passage(front, x, y, v)
    expected = slope * y - width * np.sqrt(np.log(2)) / v  # half the peak, ahead of the crest
    assert np.allclose(passage.arrival_times(), expected, atol=2e-4)
    summary = summarise(passage, footprint=1.5)
    assert summary.cone and abs(summary.cone_wave_speed / c - 1) < 1e-3
    # A front bent forward (subsonic ground) is no cone.
    ahead = np.exp(-(((x[:, None] - 0.3 * y[None, :]) / width) ** 2))
    assert not summarise(_passage(ahead, x, y, v), footprint=1.5).cone


@pytest.mark.slow
def test_ground_under_the_track_moves_with_the_ballast(tmp_path):
    # Two routes to the same ground motion under a moving axle: the track's own
    # frequency-domain solution (ballast displacement, through the reduced compliance table
    # and the Bloch sum) and the section driven by the subgrade forces (direct solves,
    # k = 0 only), averaged over the footprint across the track.  The direct solves know
    # the section's hysteretic loss only, so the track takes it too (with the causal
    # default the two routes differ by 2.4 % in peak and by 4 % of it at most here).
    from fmu_track.fem25d.subgrade import Fem25dSubgrade
    from fmu_track.fourier import time_from_spectrum
    from fmu_track.ground import ground_passage
    from fmu_track.moving_load import unit_load_spectrum
    from fmu_track.rail import Rail
    from fmu_track.support import SupportChain
    from fmu_track.track import Track

    soil = Soil(2 * 100.0**2 * 1900 * 1.3, 0.3, 1900.0, 0.04)
    spec = MeshSpec(half_width=20, depth=10, max_frequency=15, absorbing_thickness=20, fine_width=10)
    d = 0.6
    ground = Fem25dSubgrade((Layer(0, 10, soil),), (), spec, 1.5, d, d, causal=False, cache_dir=str(tmp_path))
    track = Track(Rail(2.1e11, 3.04e-5, 60.0), d, SupportChain(1.5e8, 3e4, 150.0, 1.5e8, 5e4, 400.0, ground))
    speed, load = 40.0, 1e5
    passage = ground_passage(track, [0.0], [load], speed, executor=None)
    under = passage.surface_y <= ground.footprint_length
    fe = passage.surface[:, under].mean(axis=1)  # over the footprint, at x = -v t
    n, dt = 4096, 0.002
    omega = 2 * np.pi * np.fft.fftfreq(n, dt)
    t0 = -2.0
    rail = unit_load_spectrum(track, np.array([0.0]), omega, speed)[0] * load * np.exp(1j * omega * t0)
    ballast = time_from_spectrum(rail * track.support.responses(omega, omega / speed)["ballast"], dt).real
    t = t0 + np.arange(n) * dt
    expected = np.interp(-passage.x / speed, t, ballast)
    assert np.abs(fe - expected).max() < 0.03 * expected.max(), (fe.max(), expected.max())


SMALL_SITE = """
name = "small-embankment"
[rail]
youngs_modulus = 2.1e11
second_moment = 3.04e-5
mass_per_length = 60.0
loss_factor = 0.02
[pad]
stiffness = 1.5e8
damping = 3.0e4
[sleeper]
mass = 150.0
spacing = 0.6
footprint_length = 1.3
footprint_width = 0.25
[ballast]
stiffness = 1.5e8
damping = 5.0e4
mass = 400.0
[subgrade]
type = "fem25d"
half_width = 20.0
depth = 10.0
max_frequency = 12.0
absorbing_thickness = 20.0
[[subgrade.layer]]
bottom = 2.0
youngs_modulus = 4.0e7
poisson_ratio = 0.35
density = 1900.0
damping_ratio = 0.05
[[subgrade.layer]]
bottom = 10.0
youngs_modulus = 1.2e8
poisson_ratio = 0.3
density = 2000.0
damping_ratio = 0.03
[[subgrade.block]]
vertices = [[3.0, 0.0], [40.0, 0.0], [40.0, 2.0], [6.0, 2.0]]
air = true
"""


@pytest.mark.slow
def test_ground_and_stress_commands_write_their_results(tmp_path, monkeypatch, capsys):
    import json

    from cosim.cli import main

    monkeypatch.chdir(tmp_path)
    (tmp_path / "site.toml").write_text(SMALL_SITE)
    assert main(["ground", "site.toml", "--train", "regional", "--speed", "100", "--out", "g", "--json"]) == 0
    ground = json.loads(capsys.readouterr().out)["speeds"][0]
    assert ground["speed_kmh"] == pytest.approx(100.0) and ground["peak_surface_displacement_mm"] > 0
    for key in ("field_csv", "arrival_csv", "plot"):
        assert (tmp_path / ground[key]).stat().st_size > 0
    assert main(["stress", "site.toml", "--train", "regional", "--speeds", "50,150", "--out", "s", "--json"]) == 0
    stress = json.loads(capsys.readouterr().out)
    assert [round(r["speed_kmh"]) for r in stress["speeds"]] == [50, 150]
    assert all(r["peak_stress_kpa"] > 0 and r["influence_area_m2"] > 0 for r in stress["speeds"])
    header = (tmp_path / stress["csv"]).read_text().splitlines()[0]
    assert header == "y_m,z_m,stress_50kmh_kpa,stress_150kmh_kpa"
