"""The same FMUs under a second co-simulation engine: libcosim (Open Simulation Platform),
whose fixed-step algorithm is Jacobi.  Our master, run as Jacobi, must give the same
contact forces, and Jacobi must stay close to Gauss-Seidel."""
import numpy as np
import pytest
from fmpy import read_model_description

from cosim.coupling import vehicle_on_track, write_scenario
from cosim.fmu_build import build_track_fmu, build_vehicle_fmu
from cosim.master import run
from cosim.scenario import load_scenario
from fmu_track.site import load_site
from vehicle_models.vehicle import load_vehicle, static_wheel_forces

libcosim = pytest.importorskip("libcosimpy")

SPEED, X0, DT, DURATION = 193 / 3.6, 20.0, 1e-4, 0.05


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    folder = tmp_path_factory.mktemp("libcosim")
    track = build_track_fmu(load_site("kingston-site1"), 4, folder / "track.fmu", DT)
    vehicle = build_vehicle_fmu(load_vehicle("acela-power-car"), folder / "vehicle.fmu")
    return folder, track.path, vehicle


def libcosim_contact_forces(track, vehicle) -> np.ndarray:
    """Wheel 1's contact force at every communication point, under libcosim.  libcosim
    connects outputs to inputs only: the parameters that our master passes as connections
    (compliances, static loads) are given as initial values."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    models = {"track": read_model_description(str(track)), "vehicle": read_model_description(str(vehicle))}
    vr = {n: {v.name: v.valueReference for v in md.modelVariables} for n, md in models.items()}
    start = {v.name: v.start for v in models["track"].modelVariables}
    execution = CosimExecution.from_step_size(int(round(DT * 1e9)))  # nanoseconds
    index = {name: execution.add_local_slave(CosimLocalSlave(fmu_path=str(path), instance_name=name))
             for name, path in (("vehicle", vehicle), ("track", track))}

    def initial(fmu, name, value):
        assert execution.real_initial_value(index[fmu], vr[fmu][name], float(value))

    initial("track", "preload_speed", SPEED)
    initial("track", "input_delay", 1.0)
    initial("vehicle", "speed", SPEED)
    initial("vehicle", "x0", X0)
    initial("vehicle", "input_delay", 1.0)
    initial("vehicle", "irregularity_scale", 0.0)
    initial("vehicle", "roughness_amplitude", 2e-5)  # a 20 um, 0.5 m wavelength roughness
    initial("vehicle", "roughness_wavelength", 0.5)
    initial("vehicle", "track_compliance", start["instantaneous_compliance"])
    initial("vehicle", "track_compliance_2", start["two_step_compliance"])
    static = static_wheel_forces(load_vehicle("acela-power-car")) / 2
    for i in range(1, 5):
        w = f"wheel[{i}]"
        initial("track", f"{w}.preload_force", static[i - 1])
        for a, av, b, bv in (("vehicle", f"{w}.force", "track", f"{w}.force"),
                             ("vehicle", f"{w}.position", "track", f"{w}.position"),
                             ("track", f"{w}.rail_free_displacement", "vehicle", f"{w}.rail_free_displacement")):
            assert execution.connect_real_variables(index[a], vr[a][av], index[b], vr[b][bv]) == 0
    observer = CosimObserver.create_time_series()
    execution.add_observer(observer)
    force = vr["vehicle"]["wheel[1].contact_force"]
    observer.start_time_series(index["vehicle"], force, CosimVariableType.REAL)
    assert execution.simulate_until(int(round(DURATION * 1e9)))
    steps = int(round(DURATION / DT))
    _, _, samples = observer.time_series_real_samples(index["vehicle"], force, 0, steps + 1)
    return np.array(samples)


def our_contact_forces(folder, track, vehicle, algorithm, duration=DURATION) -> np.ndarray:
    text = vehicle_on_track(algorithm, track, vehicle, folder / algorithm, SPEED, X0, duration, DT, algorithm)
    text = text.replace("[fmu.vehicle.parameters]", "[fmu.vehicle.parameters]\nirregularity_scale = 0.0\n"
                        "roughness_amplitude = 2e-5\nroughness_wavelength = 0.5")
    result = run(load_scenario(write_scenario(folder / f"{algorithm}.toml", text)), show_progress=False)
    return result.column("vehicle", "wheel[1].contact_force")


def test_libcosim_runs_the_fmus_as_our_jacobi_master_does(fmus):
    folder, track, vehicle = fmus
    theirs = libcosim_contact_forces(track, vehicle)
    ours = our_contact_forces(folder, track, vehicle, "jacobi")
    n = min(theirs.size, ours.size)
    assert n >= 500
    assert np.allclose(theirs[:n], ours[:n], rtol=1e-9, atol=0)


def test_jacobi_gives_the_steady_contact_force_of_gauss_seidel(fmus):
    """Under Jacobi both FMUs are told that every force reaches the track a step late.  In
    steady state under the 107 Hz roughness the contact force then has the amplitude and
    phase of Gauss-Seidel (the scheme the monolithic reference and eq. 3-30 check; the
    slow test_monolithic checks Jacobi against the monolithic reference too)."""
    folder, track, vehicle = fmus
    duration = 0.2
    t = np.arange(int(round(duration / DT)) + 1) * DT
    frequency = SPEED / 0.5
    steady = t > 0.1
    basis = np.stack([np.cos(2 * np.pi * frequency * t[steady]), np.sin(2 * np.pi * frequency * t[steady]),
                      np.ones(steady.sum())], axis=1)
    fits = []
    for algorithm in ("jacobi", "gauss-seidel"):
        force = our_contact_forces(folder, track, vehicle, algorithm, duration)
        c = np.linalg.lstsq(basis, force[steady], rcond=None)[0]
        fits.append(c[0] + 1j * c[1])
    jacobi, seidel = fits
    assert abs(seidel) > 2e3  # the roughness drives the contact force
    assert abs(abs(jacobi) / abs(seidel) - 1) < 0.01
    assert abs(np.angle(jacobi / seidel, deg=True)) < 1.0
