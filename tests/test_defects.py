"""Hanging ties in the time domain: fixed sources on the periodic kernels (fmu_track.defects)
against the exact Green's function of the track with the defects (the core's dynamic-
stiffness model of the non-periodic track, an independent route: no Dyson equation, no
fixed forces).  Loads and receivers sit on the kernels' grid, where the kernels hold the
exact values, so what is measured is the fixed-source scheme itself."""
import dataclasses

import numpy as np
import pytest
from defect_sites import hanging_tie_site

from fmu_track.convolution import Convolution, WithDefects
from fmu_track.defects import baseline, build_defect_kernel, defect_supports
from fmu_track.kernel import _samples, build_kernel
from fmu_track.site import load_site
from fmu_track.track import greens

DT = 1e-3


def with_hanging_ties(track, supports, **changes):
    chain = dataclasses.replace(track.support, **changes)
    return dataclasses.replace(track, overrides={m: chain for m in supports})


@pytest.fixture(scope="module")
def site_track():
    return load_site("kingston-site1").track()


def exact_kernel(track, dt, lags, receivers, sources):
    """h(x_r, x_s, lag) of `track` for a force held over one step, lags 1 .. lags."""
    n = 4096
    omega = 2 * np.pi * np.fft.rfftfreq(4 * n, dt / 4)
    g = np.moveaxis(greens(track, receivers, sources, omega), 0, -1)
    return _samples(g, omega, dt, 4, n, 1.0)[..., 1:lags + 1]


def run(conv, path, forces):
    """Push force k at path[k], read the displacement at path[k + 1]."""
    out = []
    for k, f in enumerate(forces):
        conv.push([f], [path[k]])
        out.append(conv.response("displacement", [path[k + 1]])[0])
    return np.array(out)


def reference(h, cells, forces):
    """The plain convolution sum of the exact kernel h[receiver cell, source cell, lag]."""
    out = np.zeros(forces.size)
    for n in range(forces.size):
        k = np.arange(n + 1)
        out[n] = np.sum(h[cells[n + 1], cells[k], n - k] * forces[k])
    return out


def scheme_error(site_track, dt, supports, changes, steps_per_cell):
    """A wheel rolling one grid cell every `steps_per_cell` steps from 1.5 m before the
    first defect to beyond the last, under a force with a static part and broadband
    noise: the largest difference from the exact track relative to the defects' effect
    (the largest difference between the exact track with and without them), and that
    effect relative to the peak."""
    track = with_hanging_ties(site_track, supports, **changes)
    kernel = build_kernel(site_track, dt, phases=8, reach=8.0)
    step = track.spacing / 8
    steps = min(kernel.lags, int((supports[-1] * track.spacing + 3.0) / step) * steps_per_cell)
    path = np.round((-1.5 + (np.arange(steps + 1) // steps_per_cell) * step) / step) * step
    forces = 1e5 * (1 + 0.3 * np.random.default_rng(3).standard_normal(steps))
    grid = np.unique(path)
    index = np.searchsorted(grid, path)
    conv = WithDefects(kernel, build_defect_kernel(track, kernel), defect_supports(track) * track.spacing, 1)
    ours = run(conv, path, forces)
    exact = reference(exact_kernel(track, dt, kernel.lags, grid, grid), index, forces)
    periodic = reference(exact_kernel(baseline(track), dt, kernel.lags, grid, grid), index, forces)
    # The periodic kernels alone are the exact periodic track on the grid.
    assert np.abs(run(Convolution(kernel, 1), path, forces) - periodic).max() < 1e-4 * np.abs(periodic).max()
    effect = np.abs(exact - periodic).max()
    return np.abs(ours - exact).max() / effect, effect / np.abs(exact).max()


@pytest.mark.parametrize("supports", [[0], [0, 1, 2]])  # three in a row: the defects interact
def test_a_load_over_hanging_ties_matches_the_exact_track(site_track, supports):
    error, effect = scheme_error(site_track, DT, supports, {"ballast_stiffness": 7e3}, 1)
    assert effect > 0.2  # the hanging ties matter
    assert error < 0.01


def test_the_multirate_sums_of_a_track_with_defects_keep_the_plain_sums(site_track):
    """The periodic kernels and the defects' own sum their late lags over blocks (levels of
    their own for the defects' forces): over six memories of four wheels passing three
    hanging ties at 50 m/s under forces with a static part and noise, the rail under the
    wheels and the free displacement stay within 1e-3 of the peak of the plain sums
    (measured 1.4e-4), while the ties' fixed forces reach 96 kN of the wheels' 100 kN."""
    pytest.importorskip("numba")
    track = with_hanging_ties(site_track, [0, 1, 2], ballast_stiffness=7e3)
    kernel = build_kernel(site_track, 5e-4, phases=8, reach=8.0)
    defects = build_defect_kernel(track, kernel)
    at = defect_supports(track) * track.spacing
    runs = []
    for multirate in (True, False):
        conv = WithDefects(kernel, defects, at, 4, multirate=multirate)
        assert bool(conv.fixed.levels) == multirate and bool(conv.main.levels) == multirate
        rng = np.random.default_rng(9)
        steps = 6 * kernel.lags
        x = at[0] - 6.0 + np.array([0.0, -2.85, -10.7, -13.6])
        u, free, out, fixed = np.zeros(4), np.zeros(4), [], []
        conv.start(np.stack([x - 2 * 50 * kernel.dt, x - 50 * kernel.dt]), x, u, free)
        for n in range(steps):
            conv.advance(1e5 * (1 + 0.3 * rng.standard_normal(4)), x + 50 * n * kernel.dt, u, free)
            out.append(np.concatenate([u, free]))
            fixed.append(np.abs(conv.fixed_forces()).max())
        runs.append(np.array(out))
        conv.close()
    assert max(fixed) > 0.5 * 1e5  # the ties take part
    blocks, plain = runs
    assert np.abs(blocks - plain).max() <= 1e-3 * np.abs(plain).max()


@pytest.mark.parametrize("threaded", [False, True])
def test_the_compiled_step_of_a_track_with_defects_is_its_advance(site_track, threaded):
    """What the track FMU calls every step: WithDefects.advancer on arrays in place gives
    advance()'s displacements, free displacements and fixed forces to rounding (with the
    worker thread summing the main convolution ahead, or not); a force that is not finite,
    a wheel outside the bounds or a defect beyond them leaves everything as it was."""
    pytest.importorskip("numba")
    from fmu_track import convolution
    if threaded and not convolution.WORKER_AVAILABLE:
        pytest.skip("the worker thread is POSIX only")
    track = with_hanging_ties(site_track, [0, 1, 2], ballast_stiffness=7e3)
    kernel = build_kernel(site_track, 5e-4, phases=8, reach=8.0)
    defects = build_defect_kernel(track, kernel)
    at = defect_supports(track) * track.spacing
    plain, bound = WithDefects(kernel, defects, at, 4), WithDefects(kernel, defects, at, 4)
    forces, positions, u_now, free_now = (np.zeros(4) for _ in range(4))
    step = bound.advancer(forces, positions, u_now, free_now, -60.0, 60.0, ahead_thread=threaded)
    rng = np.random.default_rng(12)
    x = at[0] - 6.0 + np.array([0.0, -2.85, -10.7, -13.6])
    before = np.stack([x - 2 * 40 * kernel.dt, x - 40 * kernel.dt])
    u, free = np.zeros(4), np.zeros(4)
    for conv in (plain, bound):
        conv.start(before, x, u, free)
    for n in range(3 * kernel.lags):
        f = 1e5 * (1 + 0.3 * rng.standard_normal(4))
        plain.advance(f, x + (40 * n + 5 * n * n * kernel.dt) * kernel.dt, u, free)
        forces[:], positions[:] = f, x + (40 * n + 5 * n * n * kernel.dt) * kernel.dt
        assert step()
        scale = np.abs(u).max()
        assert np.abs(u_now - u).max() <= 1e-12 * scale and np.abs(free_now - free).max() <= 1e-12 * scale
        for ahead in (0, 1, 2):
            assert np.allclose(bound.fixed_forces(ahead), plain.fixed_forces(ahead), rtol=1e-12, atol=1e-9)
    state = [a.copy() for a in (bound.main._hv, bound.fixed._hv, bound.fixed._state, bound._fixed)]
    for bad_force, bad_position in ((np.nan, 30.0), (1e5, 60.5)):
        forces[:], positions[:] = 1e5, positions + 40 * kernel.dt
        forces[2], positions[1] = bad_force, bad_position
        assert not step()
        for kept, now in zip(state, (bound.main._hv, bound.fixed._hv, bound.fixed._state, bound._fixed)):
            assert np.array_equal(kept, now)
    for conv in (plain, bound):
        conv.close()
    # A defect beyond the modelled track: refused before anything is recorded.
    short = WithDefects(kernel, defects, at, 4)
    step = short.advancer(forces, positions, u_now, free_now, -60.0, at[-1] - 0.1)
    short.start(np.stack([x - 2 * 40 * kernel.dt, x - 40 * kernel.dt]), x, u, free)
    forces[:], positions[:] = 1e5, x
    assert not step() and short.fixed.steps == 0 and short.main.steps == 0


def test_warm_up_compiles_the_step_of_a_track_with_defects(site_track):
    """The track FMU warms its loops up on small kernels, those of defects among them: a
    run over hanging ties then finds its compiled step already compiled."""
    pytest.importorskip("numba")
    from fmu_track import convolution
    convolution.warm_up(4)
    names = ("_defects_compiled", "_advance_compiled", "_multirate_compiled", "_sum_compiled")
    compiled = {name: len(getattr(convolution, name).signatures) for name in names}
    track = with_hanging_ties(site_track, [0], ballast_stiffness=7e3)
    kernel = build_kernel(site_track, 5e-4, phases=8, reach=8.0)
    conv = WithDefects(kernel, build_defect_kernel(track, kernel), defect_supports(track) * track.spacing, 4)
    forces, positions, u, free = np.full(4, 1e5), np.zeros(4), np.zeros(4), np.zeros(4)
    step = conv.advancer(forces, positions, u, free)
    x = np.array([-3.0, -5.85, -13.7, -16.6])
    conv.start(np.stack([x - 0.04, x - 0.02]), x, u, free)
    for n in range(kernel.lags + 10):
        positions[:] = x + 0.02 * n
        assert step()
    conv.close()
    assert {name: len(getattr(convolution, name).signatures) for name in names} == compiled


def test_a_stiff_pad_converges_on_the_exact_track_at_second_order(site_track):
    """A stiffer pad reacts within the step (its dashpot on the rail's velocity), which the
    fixed force held over the step follows at second order: 28, 13 and 2.7 % of the
    pad's effect at 1e-3, 5e-4 and 2.5e-4 s (a fifth of that at the FMU's 1e-4 s)."""
    changes = {"pad_stiffness": 4e8, "pad_damping": 9e4}
    coarse, effect = scheme_error(site_track, 5e-4, [1], changes, 2)
    fine, _ = scheme_error(site_track, 2.5e-4, [1], changes, 4)
    assert effect > 0.03
    assert fine < 0.35 * coarse
    assert fine < 0.05


def test_the_sleeper_of_a_hanging_tie_moves_as_on_the_exact_track(site_track):
    """The sleeper on the hanging tie (its own chain on the rail's motion there, from the
    wheels' forces directly) and a baseline sleeper next to it (the periodic support tables
    under wheels and fixed forces), against the exact track's support responses."""
    from fmu_track.track import support_responses

    track = with_hanging_ties(site_track, [1], ballast_stiffness=7e3, ballast_damping=100.0)  # a void: no dashpot either
    kernel = build_kernel(site_track, DT, phases=8, reach=8.0, supports=True)
    step = track.spacing / 8
    steps = min(kernel.lags, int(3.0 / step))
    path = np.round((-1.0 + np.arange(steps + 1) * step) / step) * step
    forces = 1e5 * (1 + 0.3 * np.random.default_rng(5).standard_normal(steps))
    grid = np.unique(path)
    index = np.searchsorted(grid, path)
    conv = WithDefects(kernel, build_defect_kernel(track, kernel, supports=True), [track.spacing], 1)
    wanted = [("sleeper_displacement", 0), ("subgrade_force", 0)]
    ours = []
    for k, f in enumerate(forces):
        conv.push([f], [path[k]])
        ours.append(np.concatenate(conv.responses([track.spacing, 2 * track.spacing], wanted)))
    ours = np.array(ours)  # columns: sleeper 1, sleeper 2, subgrade force 1, subgrade force 2
    n = 4096
    omega = 2 * np.pi * np.fft.rfftfreq(4 * n, DT / 4)
    exact = support_responses(track, [1, 2], grid, omega)
    plain = support_responses(baseline(track), [1], grid, omega)
    for column, (key, support, tolerance) in enumerate([("sleeper", 0, 1e-4), ("sleeper", 1, 1e-2),
                                                        ("subgrade_force", 0, 1e-4), ("subgrade_force", 1, 1e-2)]):
        g = np.moveaxis(exact[key][:, support:support + 1, :], 0, -1)
        h = np.repeat(_samples(g, omega, DT, 4, n, 1.0)[..., 1:kernel.lags + 1], grid.size, axis=0)
        ref = reference(h, index, forces)
        assert np.abs(ours[:, column] - ref).max() < tolerance * np.abs(ref).max(), (key, support)
    # The hanging tie's sleeper passes little to its ballast: far less than a sound one.
    g = np.moveaxis(plain["subgrade_force"], 0, -1)
    sound = reference(np.repeat(_samples(g, omega, DT, 4, n, 1.0)[..., 1:kernel.lags + 1], grid.size, axis=0),
                      index, forces)
    assert np.abs(ours[:, 2]).max() < 0.1 * np.abs(sound).max()


def test_a_hanging_tie_deflects_more_under_a_static_load(site_track):
    """Static check against the exact track: a load held on the hanging tie settles on the
    exact static deflection there."""
    track = with_hanging_ties(site_track, [0], ballast_stiffness=7e3)
    kernel = build_kernel(site_track, DT, phases=8, reach=8.0)
    defects = build_defect_kernel(track, kernel)
    conv = WithDefects(kernel, defects, [0.0], 1)
    for _ in range(2 * kernel.lags + 2):  # the fixed force settles first, then the rail under it
        conv.push([1e5], [0.0])
    assert defects.tail_fraction < 1e-4  # the fixed forces' kernels die away within the periodic ones' memory
    exact = 1e5 * greens(track, [0.0], [0.0], [0.0])[0, 0, 0].real
    periodic = 1e5 * greens(baseline(track), [0.0], [0.0], [0.0])[0, 0, 0].real
    assert exact > 1.2 * periodic
    assert abs(conv.response("displacement", [0.0])[0] / exact - 1) < 1e-6


def test_a_defect_that_rings_longer_than_the_track_is_refused(site_track):
    """A tie hanging on a soft, undamped pad: its sleeper rings after the periodic kernels
    have forgotten the force."""
    track = with_hanging_ties(site_track, [0], ballast_stiffness=7e3, ballast_damping=1.0, pad_stiffness=1e7,
                              pad_damping=1.0)
    with pytest.raises(ValueError, match=r"beyond the 0\.\d+ s the periodic kernels remember .* give them some damping"):
        build_defect_kernel(track, build_kernel(site_track, DT, phases=8, reach=8.0))


def test_defects_on_coupled_ground_are_refused():
    track = load_site("kingston-site1-fem25d").track()
    track = with_hanging_ties(track, [0], ballast_stiffness=7e3)
    with pytest.raises(ValueError, match="couples the supports"):
        build_defect_kernel(track, None)


@pytest.fixture(scope="module")
def hanging_tie_fmu(tmp_path_factory):
    from cosim.fmu_build import build_track_fmu
    from fmu_track.fmu_interface import Sensors

    folder = tmp_path_factory.mktemp("defect_fmu")
    site = hanging_tie_site(folder, 3)
    build = build_track_fmu(site, 1, folder / "tie.fmu", DT, Sensors((3 * 0.61,), (3, 10)))
    return site, build


def opened(build, folder, name, values=None):
    """The track FMU instantiated from a folder of its own, `values` (name: value) set
    during initialisation; the instance and its value references."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(build.path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    f = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(build.path), str(folder / name)),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    f.instantiate()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    if values:
        f.setReal([vr[key] for key in values], list(values.values()))
    f.exitInitializationMode()
    return f, vr


def test_the_track_fmu_carries_a_hanging_tie(hanging_tie_fmu, tmp_path):
    """The FMU steps the engine's fixed sources (held to the exact track above), and they
    change its deflection; its sleeper sensors on the tie and on a sound support give the
    engine's answers there."""
    from fmpy.validation import validate_fmu

    site, build = hanging_tie_fmu
    assert validate_fmu(str(build.path)) == []
    f, vr = opened(build, tmp_path, "tie")
    track = site.track()
    conv = WithDefects(build.kernel, build_defect_kernel(track, build.kernel, supports=True), [3 * track.spacing], 1)
    periodic = Convolution(build.kernel, 1)
    outputs = ["wheel[1].rail_displacement", "rail[1].displacement", "sleeper[1].displacement",
               "sleeper[1].subgrade_force", "sleeper[2].displacement"]
    ours, plain, lib = [], [], []
    for n in range(400):
        x = 20.0 * n * DT
        f.setReal([vr["wheel[1].force"], vr["wheel[1].position"]], [1e5, x])
        f.doStep(n * DT, DT)
        ours.append(f.getReal([vr[name] for name in outputs]))
        conv.push([1e5], [x])
        periodic.push([1e5], [x])
        sleepers = conv.responses([3 * track.spacing, 10 * track.spacing],
                                  [("sleeper_displacement", 0), ("subgrade_force", 0)])
        lib.append([conv.response("displacement", [x])[0], conv.response("displacement", [3 * track.spacing])[0],
                    sleepers[0][0], sleepers[1][0], sleepers[0][1]])
        plain.append(periodic.response("displacement", [x])[0])
    ours, lib = np.array(ours), np.array(lib)
    assert np.allclose(ours, lib, rtol=1e-10, atol=1e-15)
    assert ours[:, 0].max() > 1.1 * max(plain)  # the wheel over the tie sinks further
    f.terminate()
    f.freeInstance()


def test_the_free_displacement_holds_the_fixed_forces_to_come(site_track):
    """One and two steps ahead, the free displacement is what the rail does if no wheel
    force comes: the fixed forces of those steps included, as the forces so far make them."""
    track = with_hanging_ties(site_track, [0, 1], ballast_stiffness=7e3)
    kernel = build_kernel(site_track, DT, phases=8, reach=8.0)
    defects = build_defect_kernel(track, kernel)
    rng = np.random.default_rng(7)
    conv = WithDefects(kernel, defects, [0.0, track.spacing], 2)
    for n in range(60):
        conv.push(1e5 * (1 + 0.3 * rng.standard_normal(2)), [-0.6 + 0.03 * n, -2.0 + 0.03 * n])
    x = np.array([1.2, -0.3])
    free = [conv.response("displacement", x, ahead) for ahead in (1, 2)]
    mutated = conv.main.response("displacement", x, 2)  # the periodic sum alone misses them
    for ahead in (1, 2):
        conv.push([0.0, 0.0], [1.25, -0.25])
        assert np.allclose(conv.response("displacement", x), free[ahead - 1], rtol=1e-12, atol=0)
    assert np.abs(mutated - free[1]).max() > 1e-3 * np.abs(free[1]).max()


def test_the_track_fmu_with_a_hanging_tie_under_a_jacobi_master(hanging_tie_fmu, tmp_path):
    """input_delay = 1: each force arrives a step late and the outputs are those of the
    step's start; the free displacement two steps on holds the fixed forces to come."""
    site, build = hanging_tie_fmu
    f, vr = opened(build, tmp_path, "jacobi", {"input_delay": 1.0})
    track = site.track()
    conv = WithDefects(build.kernel, build_defect_kernel(track, build.kernel, supports=True), [3 * track.spacing], 1)
    speed, outputs = 20.0, [vr["wheel[1].rail_displacement"], vr["wheel[1].rail_free_displacement"]]
    # At the start the outputs are those a step on from the forces before t = 0 (none here),
    # every table included: all of them read, the tie's own sleeper too.
    names = ["wheel[1].rail_velocity", "rail[1].displacement", "sleeper[1].displacement", "sleeper[2].acceleration"]
    assert f.getReal([vr[name] for name in names]) == [0.0] * 4
    for n in range(300):
        x, force = speed * n * DT, 1e5 * (1 + 0.2 * np.sin(0.3 * n))
        f.setReal([vr["wheel[1].force"], vr["wheel[1].position"]], [force, x])
        f.doStep(n * DT, DT)
        u, free = f.getReal(outputs)
        conv.push([force], [x])
        assert np.isclose(u, conv.response("displacement", [x])[0], rtol=1e-10, atol=1e-16)
        if n > 3:  # the wheel's extrapolation has three positions of the run behind it
            ahead = conv.response("displacement", [x + 2 * speed * DT], ahead=2)[0]
            assert np.isclose(free, ahead, rtol=1e-10, atol=1e-16)
        if n % 50 == 49:
            sleepers = conv.responses([3 * track.spacing, 10 * track.spacing], [("sleeper_displacement", 0)])[0]
            values = f.getReal([vr["wheel[1].rail_velocity"], vr["sleeper[1].displacement"], vr["sleeper[2].displacement"]])
            assert np.allclose(values, [conv.response("velocity", [x])[0], *sleepers], rtol=1e-10, atol=1e-16)
    f.terminate()
    f.freeInstance()


def test_a_preloaded_wheel_on_a_hanging_tie_starts_settled(hanging_tie_fmu, tmp_path):
    """The static load has moved at preload_speed for long enough that the fixed force has
    settled too: the wheel carries on as it arrived."""
    site, build = hanging_tie_fmu
    x0, v = 3 * 0.61 - 0.2, 20.0
    f, vr = opened(build, tmp_path, "preloaded", {"wheel[1].preload_force": 1e5, "preload_speed": v,
                                                  "wheel[1].position": x0, "wheel[1].force": 1e5})
    u = [f.getReal([vr["wheel[1].rail_displacement"]])[0]]
    for n in range(20):
        f.setReal([vr["wheel[1].force"], vr["wheel[1].position"]], [1e5, x0 + v * (n + 0.5) * DT])
        f.doStep(n * DT, DT)
        u.append(f.getReal([vr["wheel[1].rail_displacement"]])[0])
    f.terminate()
    f.freeInstance()
    track = site.track()
    conv = WithDefects(build.kernel, build_defect_kernel(track, build.kernel), [3 * track.spacing], 1)
    ref = []
    for n in range(-2 * build.kernel.lags, 20):
        at = x0 + v * (n + 0.5) * DT
        conv.push([1e5], [at])
        ref.append(conv.response("displacement", [x0 if n == -1 else at])[0])  # the FMU's outputs: where set
    assert np.allclose(u, ref[-21:], rtol=1e-12)


def test_build_track_takes_a_site_with_a_hanging_tie(hanging_tie_fmu, capsys, tmp_path):
    import json

    from cosim.cli import main

    site, _ = hanging_tie_fmu
    code = main(["build-track", site.source, "--wheels", "2", "--step", str(DT), "--out", str(tmp_path / "t.fmu"),
                 "--check", "100", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and (tmp_path / "t.fmu").exists()
    assert out["defect_supports"] == [3]
    assert abs(out["kernel_check"][0]["peak_difference_percent"]) < 1  # the periodic kernels under the fixed sources
