"""The FMUs as FMUs, and the co-simulation against answers that do not come through FMI:
the same library objects stepped directly, the vehicle's weight, and the frequency-domain
moving-load solution of the core."""
import re
import tempfile
import threading

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

from cosim.coupling import vehicle_on_track, write_scenario
from cosim.fmu_build import build_track_fmu, build_vehicle_fmu, track_kernel
from cosim.master import RunError, run
from cosim.scenario import ScenarioError, load_scenario, parse_scenario
from cosim.studies import kmh_to_ms
from fmu_track import convolution
from fmu_track.convolution import Convolution
from fmu_track.fmu_interface import Sensors
from fmu_track.moving_load import moving_loads
from fmu_track.site import load_site
from vehicle_models.dynamics import Motion, VehicleDynamics
from vehicle_models.vehicle import GRAVITY, load_vehicle

DT = 1e-4


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    folder = tmp_path_factory.mktemp("fmus")
    site = load_site("kingston-site1")
    track = build_track_fmu(site, 4, folder / "track.fmu", DT, Sensors((30.0,), (50,)))
    vehicle = build_vehicle_fmu(load_vehicle("acela-power-car"), folder / "vehicle.fmu")
    return folder, track, vehicle


UNPACK_ROOT = None


@pytest.fixture(scope="module", autouse=True)
def unpack_root(tmp_path_factory):
    """FMUs instantiated by hand are unpacked under pytest's temporary folders (kept for
    the last few runs only), not into a new folder of the system's each time: a track
    FMU carries tens of MB of kernels."""
    global UNPACK_ROOT
    UNPACK_ROOT = tmp_path_factory.mktemp("unpacked")
    yield


def unpacked(path) -> str:
    return extract(str(path), unzipdir=tempfile.mkdtemp(dir=UNPACK_ROOT))


def slave(path, name):
    md = read_model_description(str(path))
    f = FMU2Slave(guid=md.guid, unzipDirectory=unpacked(path),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    f.instantiate()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    return f, {v.name: v.valueReference for v in md.modelVariables}


def test_fmpy_validate_finds_no_problem(fmus):
    _, track, vehicle = fmus
    assert validate_fmu(str(track.path)) == []
    assert validate_fmu(str(vehicle)) == []
    md = read_model_description(str(track.path))
    units = {v.name: v.unit for v in md.modelVariables}
    assert units["wheel[1].force"] == "N" and units["wheel[1].rail_displacement"] == "m"
    assert all(u.dependencies == [] for u in md.outputs)


def workers() -> int:
    return sum(t.name == convolution.WORKER_NAME and t.is_alive() for t in threading.enumerate())


def test_two_track_instances_do_not_interfere_and_match_the_library(fmus):
    """Two instances in one process, the first summing ahead on a worker thread where the
    process has a processor for one (the second then sums in its steps): each gives the
    library's answer, and terminate ends the worker."""
    _, track, _ = fmus
    expected_workers = 1 if convolution.worker_default() else 0
    a, vr = slave(track.path, "a")
    b, _ = slave(track.path, "b")
    conv = Convolution(track.kernel, 4)
    x = np.array([20.0, 17.151, 9.256, 6.407])
    for n in range(300):
        # A jolt every 50 steps: the track then cannot reuse its free response.
        pos = x + 30.0 * n * DT + (3e-3 if n % 50 == 7 else 0.0)
        forces = [1e5, 1e5, 9e4, 9e4]
        a.setReal([vr[f"wheel[{i}].force"] for i in range(1, 5)] + [vr[f"wheel[{i}].position"] for i in range(1, 5)],
                  forces + pos.tolist())
        b.setReal([vr["wheel[1].position"]], [100.0])
        a.doStep(n * DT, DT)
        b.doStep(n * DT, DT)
        conv.push(forces, pos)
        if n % 50 in (7, 8, 9, 49):
            ua = a.getReal([vr[f"wheel[{i}].rail_displacement"] for i in range(1, 5)])
            assert np.allclose(ua, conv.response("displacement", pos), rtol=1e-12, atol=0)
    assert b.getReal([vr["wheel[1].rail_displacement"]]) == [0.0]
    assert workers() == expected_workers
    for f in (a, b):
        f.terminate()
        f.freeInstance()
    assert workers() == 0


def test_the_worker_thread_changes_nothing_but_the_time_and_ends_with_the_run(smooth_run, fmus, monkeypatch):
    """The smooth run again with the worker thread turned off (TRACKFMU_WORKER=0): the same
    contact forces and rail displacements to rounding; no worker outlives either run."""
    result, _ = smooth_run
    assert workers() == 0
    monkeypatch.setenv("TRACKFMU_WORKER", "0")
    assert not convolution.worker_default()
    folder, _, _ = fmus
    alone = run(load_scenario(folder / "smooth.toml"), show_progress=False)
    assert alone.names == result.names
    # Each column to 1e-9 of its peak: the car body's acceleration on a smooth rail is tiny
    # (1e-4 m/s^2), and the rounding of 1e5 N forces moves it by 6e-11 of that.
    scale = np.abs(result.values).max(axis=0)
    assert np.all(np.abs(alone.values - result.values) <= 1e-9 * scale)
    assert workers() == 0


@pytest.mark.parametrize("case", ["nan force", "outside the track", "negative step", "other step"])
def test_bad_inputs_are_refused_with_discard(fmus, case):
    _, track, _ = fmus
    f, vr = slave(track.path, "bad")
    step = DT
    if case == "nan force":
        f.setReal([vr["wheel[1].force"]], [float("nan")])
    elif case == "outside the track":
        f.setReal([vr["wheel[1].position"]], [1e7])
    elif case == "negative step":
        step = -DT
    else:
        step = 2 * DT
    with pytest.raises(Exception, match="discard"):
        f.doStep(0.0, step)
    f.terminate()
    f.freeInstance()


def test_a_parameter_set_after_initialisation_is_refused(fmus):
    """FMI 2.0 fixes parameters once initialisation ends.  pythonfmu can only answer a
    setReal with OK or fatal, so both FMUs refuse the value, log the error and refuse every
    later step (fmi2Discard).  The master passes parameters during initialisation only:
    every co-simulation test would fail otherwise."""
    _, track, vehicle = fmus
    for path, parameter in ((track.path, "preload_speed"), (vehicle, "speed")):
        f, vr = slave(path, "late")
        f.setReal([vr[parameter]], [10.0])
        with pytest.raises(Exception, match="discard"):
            f.doStep(0.0, DT)
        f.terminate()
        f.freeInstance()


def test_a_bad_input_delay_is_logged_and_every_step_refused(fmus):
    _, track, _ = fmus
    md = read_model_description(str(track.path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    f = FMU2Slave(guid=md.guid, unzipDirectory=unpacked(track.path),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="delay")
    f.instantiate()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.setReal([vr["input_delay"]], [0.5])
    f.exitInitializationMode()
    with pytest.raises(Exception, match="discard"):
        f.doStep(0.0, DT)
    f.terminate()
    f.freeInstance()


@pytest.fixture(scope="module")
def smooth_run(fmus):
    folder, track, vehicle = fmus
    speed = 40.0
    text = vehicle_on_track("smooth", track.path, vehicle, folder / "out", speed, 20.0, 0.3)
    text = text.replace("[fmu.vehicle.parameters]", "[fmu.vehicle.parameters]\nirregularity_scale = 0.0")
    return run(load_scenario(write_scenario(folder / "smooth.toml", text)), show_progress=False), speed


def test_static_contact_forces_carry_the_vehicle_weight(smooth_run):
    result, _ = smooth_run
    v = load_vehicle("acela-power-car")
    total = sum(result.column("vehicle", f"wheel[{i}].contact_force") for i in range(1, 5))
    # Per rail: half the weight; the smooth run stays at equilibrium over the bay-passing ripple.
    assert abs(total[0] / (v.total_mass * GRAVITY / 2) - 1) < 1e-3
    assert abs(total.mean() / (v.total_mass * GRAVITY / 2) - 1) < 1e-3


def test_a_train_faster_than_the_multirate_tail_is_set_up_for_is_warned_of(smooth_run, fmus):
    """The master hands on what the FMUs log as warnings; the track warns once of a train
    above MULTIRATE_TOP_SPEED, whose multirate error bound grows as the square of its speed."""
    result, _ = smooth_run
    assert result.summary()["fmu_warnings"] == []
    folder, track, vehicle = fmus
    text = vehicle_on_track("fast", track.path, vehicle, folder / "fast", 110.0, 20.0, 20 * DT)
    summary = run(load_scenario(write_scenario(folder / "fast.toml", text)), show_progress=False).summary()
    assert len(summary["fmu_warnings"]) == 1
    assert "preload_speed = 110 m/s is above the 100 m/s" in summary["fmu_warnings"][0]
    assert summary["fmu_warnings"][0].startswith("track: ")


def test_a_train_accelerating_past_the_multirate_top_speed_is_warned_of_once(fmus):
    """Not only the preload: a wheel that comes to move faster than MULTIRATE_TOP_SPEED
    during the run is warned of, once, and the run goes on."""
    folder, track, vehicle = fmus
    steps = 40
    text = vehicle_on_track("ramp", track.path, vehicle, folder / "ramp", 99.9, 20.0, steps * DT)
    # From 99.9 m/s, 250 m/s^2 passes 100 m/s after 4 ms, at the 4th of 40 steps.
    text = text.replace("[fmu.vehicle.parameters]", "[fmu.vehicle.parameters]\nacceleration = 250.0")
    result = run(load_scenario(write_scenario(folder / "ramp.toml", text)), show_progress=False)
    warnings = result.summary()["fmu_warnings"]
    assert len(warnings) == 1 and warnings[0].startswith("track: ")
    assert re.search(r"a wheel moving at 100\.\d+ m/s is above the 100 m/s", warnings[0])
    assert result.values.shape[0] == steps + 1 and np.all(np.isfinite(result.values))


def test_a_track_fmu_built_for_slower_wheels_warns_above_its_own_top_speed(fmus):
    """build_track_fmu(top_speed=...) sets the multirate sum up for wheels up to that speed
    (its plan, in the FMU's configuration, says so) and the FMU warns above it, once."""
    folder, _, vehicle = fmus
    slow = build_track_fmu(load_site("kingston-site1"), 4, folder / "slow.fmu", DT, top_speed=30.0)
    with pytest.raises(ValueError, match="must be a speed > 0"):
        build_track_fmu(load_site("kingston-site1"), 4, folder / "never.fmu", DT, top_speed=-1.0)
    assert not (folder / "never.fmu").exists()
    for speed, warned in ((25.0, 0), (40.0, 1)):
        text = vehicle_on_track(f"slow{speed:g}", slow.path, vehicle, folder / "slow", speed, 20.0, 20 * DT)
        warnings = run(load_scenario(write_scenario(folder / "slow.toml", text)),
                       show_progress=False).summary()["fmu_warnings"]
        assert len(warnings) == warned
    assert "preload_speed = 40 m/s is above the 30 m/s" in warnings[0]

def test_a_failing_fmu_is_named_with_its_own_message(fmus):
    """fmpy keeps one logger callback for the whole process; the master still tells which
    FMU said what, from the instance name each gives."""
    folder, track, vehicle = fmus
    text = vehicle_on_track("off", track.path, vehicle, folder / "off", 40.0, 1e5, 20 * DT)
    with pytest.raises(RunError, match=r"FMU 'track' failed .*track: .*outside the modelled track"):
        run(load_scenario(write_scenario(folder / "off.toml", text)), show_progress=False)


def test_cosimulation_equals_the_library_stepped_directly(smooth_run, fmus):
    """The same vehicle and track objects, no FMI: the FMUs and the master add nothing."""
    result, speed = smooth_run
    _, track, _ = fmus
    v = load_vehicle("acela-power-car")
    dyn = VehicleDynamics(v, DT, Motion(20.0, speed), compliance=track.kernel.instantaneous_compliance)
    conv = Convolution(track.kernel, 4)
    static, x = dyn.static_wheel_forces, dyn.wheel_positions()
    for m in range(conv.lags, 0, -1):
        conv.push(static, x - speed * (m - 0.5) * DT)
    past = [x - 2 * speed * DT, x - speed * DT]

    def free(x):
        # The track FMU gives the free displacement where the wheel will be a step later,
        # extrapolated quadratically from its last three positions.
        past.append(x)
        del past[:-3]
        return conv.response("displacement", 3 * past[2] - 3 * past[1] + past[0], ahead=1)

    rail_free = free(x)
    # The vehicle FMU settles on the rail under its static loads: free plus compliance times them.
    dyn.equilibrate(rail_free + track.kernel.instantaneous_compliance * static)
    forces = [dyn.contact_force.copy()]
    for _ in range(result.scenario.steps):
        f = dyn.step(rail_free)
        x = dyn.wheel_positions()
        conv.push(f, x)
        rail_free = free(x)
        forces.append(dyn.contact_force.copy())
    got = result.column("vehicle", "wheel[1].contact_force")
    assert np.allclose(got, np.array(forces)[:, 0], rtol=1e-9)


def test_cosimulated_deflection_matches_the_frequency_domain_moving_load(smooth_run):
    """On a smooth rail the wheels carry nearly constant loads: the co-simulated rail
    deflection under the leading wheel is the moving-load answer for those loads."""
    result, speed = smooth_run
    v = load_vehicle("acela-power-car")
    loads = np.array([result.column("vehicle", f"wheel[{i}].contact_force")[-2000:].mean() for i in range(1, 5)])
    offsets = v.wheelset_offsets()[0] - v.wheelset_offsets()
    ref = moving_loads(load_site("kingston-site1").track(), offsets, loads, speed)
    u = result.column("track", "wheel[1].rail_displacement")[-2000:]
    want = ref.under_axle(0)
    assert abs(u.max() / want.max() - 1) < 0.01
    assert abs(u.mean() / want.mean() - 1) < 0.01


def test_a_vehicle_with_its_own_contact_couples_through_the_rail_input(fmus):
    """A vehicle FMU from elsewhere brings its own contact and knows nothing of the track.
    Our vehicle stands in for one: no track compliance, and the master's [[rail_input]]
    hands it the free displacement plus the compliance times its forecast force.  Under a
    harmonic roughness it must give the peak contact force of our implicit coupling within
    1 % (measured 0.07 %), and past the start every wheel's force within 5 % of the dynamic
    range (measured 1.9 %: the vehicle's side of the loop is now explicit; 8.5 % without the
    forecast term)."""
    folder, track, vehicle = fmus
    forces = {}
    for case in ("ours", "rail input", "free displacement alone"):
        text = vehicle_on_track(case, track.path, vehicle, folder / case, kmh_to_ms(193.0), 20.0, 0.3,
                                rail_input=case != "ours")
        text = text.replace("[fmu.vehicle.parameters]", "[fmu.vehicle.parameters]\nroughness_amplitude = 2e-5\n"
                            "roughness_wavelength = 0.5")
        if case == "free displacement alone":  # force_scale = 0 drops the forecast term
            text = text.replace('compliance = "track.instantaneous_compliance"\n',
                                'compliance = "track.instantaneous_compliance"\nforce_scale = 0.0\n')
        result = run(load_scenario(write_scenario(folder / f"{case}.toml", text)), show_progress=False)
        forces[case] = np.stack([result.column("vehicle", f"wheel[{i}].contact_force") for i in range(1, 5)])
    ours, theirs = forces["ours"], forces["rail input"]
    later = slice(int(0.01 / DT), None)
    span = ours.max() - ours.min()
    assert span > 5e3  # the roughness does excite the contact: not two flat lines
    assert abs(theirs.max() / ours.max() - 1) < 0.01
    deviation = np.abs(theirs[:, later] - ours[:, later]).max()
    assert deviation < 0.05 * span
    # The forecast term is what makes it: without it the deviation is some four times larger.
    assert np.abs(forces["free displacement alone"][:, later] - ours[:, later]).max() > 2 * deviation


def test_a_bad_scenario_fails_before_any_fmu_loads(tmp_path):
    with pytest.raises(ScenarioError, match="step"):
        parse_scenario({"duration": 1.0, "fmu": {"a": {"path": "x.fmu"}}}, "s.toml")
    with pytest.raises(ScenarioError, match="names no FMU"):
        parse_scenario({"step": 1e-4, "duration": 1e-3, "fmu": {"a": {"path": "x.fmu"}},
                        "connection": [{"from": "b.y", "to": "a.x"}]}, "s.toml")
    with pytest.raises(ScenarioError, match="algorithm"):
        parse_scenario({"step": 1e-4, "duration": 1e-3, "algorithm": "newton", "fmu": {"a": {"path": "x.fmu"}}}, "s.toml")
    rail = {"from": "track.wheel[1].rail_free_displacement", "compliance": "track.instantaneous_compliance",
            "force": "car.wheel[1].force", "to": "car.wheel[1].rail"}
    two = {"track": {"path": "t.fmu"}, "car": {"path": "c.fmu"}}
    with pytest.raises(ScenarioError, match="gauss-seidel only"):
        parse_scenario({"step": 1e-4, "duration": 1e-3, "algorithm": "jacobi", "fmu": two, "rail_input": [rail]},
                       "s.toml")
    with pytest.raises(ScenarioError, match="must step before the track"):
        parse_scenario({"step": 1e-4, "duration": 1e-3, "order": ["track", "car"], "fmu": two, "rail_input": [rail]},
                       "s.toml")
    with pytest.raises(ScenarioError, match="needs 'from', 'compliance', 'force' and 'to'"):
        parse_scenario({"step": 1e-4, "duration": 1e-3, "fmu": two, "rail_input": [{"from": rail["from"]}]}, "s.toml")
    with pytest.raises(ScenarioError, match="no such file"):
        run(parse_scenario({"step": 1e-4, "duration": 1e-3, "fmu": {"a": {"path": str(tmp_path / "x.fmu")}}}, "s.toml"))


def test_kernel_cache_is_used_and_a_damaged_cache_is_rebuilt(tmp_path):
    site = load_site("kingston-site2")
    first, cached = track_kernel(site, 1e-3, False, tmp_path)
    assert not cached
    again, cached = track_kernel(site, 1e-3, False, tmp_path)
    assert cached and np.array_equal(first.tables["displacement"], again.tables["displacement"])
    (path,) = tmp_path.glob("kernel-*.npz")
    path.write_bytes(b"damaged")
    rebuilt, cached = track_kernel(site, 1e-3, False, tmp_path)
    assert not cached and np.array_equal(first.tables["displacement"], rebuilt.tables["displacement"])


def test_a_bad_vehicle_parameter_is_logged_and_every_step_refused_never_fatal(fmus):
    _, _, vehicle = fmus
    md = read_model_description(str(vehicle))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    f = FMU2Slave(guid=md.guid, unzipDirectory=unpacked(vehicle),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bad")
    f.instantiate()
    f.setupExperiment(startTime=0.0)
    f.setReal([vr["speed"]], [-5.0])
    f.enterInitializationMode()  # no fmi2Fatal: the FMU logs the error and carries on
    f.exitInitializationMode()
    with pytest.raises(Exception, match="discard"):
        f.doStep(0.0, DT)
    f.terminate()
    f.freeInstance()


def test_the_master_keeps_a_bounded_log_of_what_the_fmus_say():
    """An FMU that logs every step must not fill the memory: the last messages for error
    reports, the first warnings for the result, and a count of the rest."""
    from fmpy.fmi2 import fmi2OK, fmi2Warning

    from cosim.master import _last_messages, _Log

    log = _Log()
    for k in range(3 * _Log.KEEP):
        log.append(("track", fmi2Warning if k % 10 == 0 else fmi2OK, f"message {k}"))
    assert len(log.recent) == _Log.KEEP
    last = 3 * _Log.KEEP - 1
    assert _last_messages(log) == f"track: message {last - 2}; track: message {last - 1}; track: message {last}"
    kept = log.warnings_kept()
    assert kept[:2] == ["track: message 0", "track: message 10"] and len(kept) == _Log.WARNINGS + 1
    assert kept[-1] == f"(and {3 * _Log.KEEP // 10 - _Log.WARNINGS} more warnings)"
    assert _last_messages(_Log()) == "no message"


AFTER_A_RUN = """
import gc, sys
from pathlib import Path
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from cosim.coupling import vehicle_on_track, write_scenario
from cosim.master import run
from cosim.scenario import load_scenario

track, vehicle, folder = map(Path, sys.argv[1:4])
text = vehicle_on_track("short", track, vehicle, folder / "short", 40.0, 20.0, 1e-3)
run(load_scenario(write_scenario(folder / "short.toml", text)), show_progress=False)
gc.collect()  # the run's FMUs and whatever they registered are gone
md = read_model_description(str(track))
vr = {v.name: v.valueReference for v in md.modelVariables}
f = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(track), str(folder / "after")),
              modelIdentifier=md.coSimulation.modelIdentifier, instanceName="after")
f.instantiate(loggingOn=True)  # fmpy's own callbacks, through its logger proxy
f.setupExperiment(startTime=0.0)
f.enterInitializationMode()
f.setReal([vr["input_delay"]], [0.5])
f.exitInitializationMode()  # logs the error
print("alive", flush=True)
"""


def test_an_fmu_that_logs_after_a_run_does_not_take_the_process_down(fmus, tmp_path):
    """fmpy forwards every FMU's log to the last callback registered with its proxy; a
    master that registered one of its own and let it go with its run would leave the next
    FMU that logs calling freed memory (this crashed the test suite once)."""
    import subprocess
    import sys

    _, track, vehicle = fmus
    done = subprocess.run([sys.executable, "-c", AFTER_A_RUN, str(track.path), str(vehicle), str(tmp_path)],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "input_delay = 0.5" in done.stdout and "alive" in done.stdout
