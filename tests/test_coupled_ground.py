"""Ground that couples the supports, in the fixed frame (fmu_track.coupled_ground): the Bloch
formula against the exact Green's function of fmu_track.track, the FFT over cells against
the formula summed directly, and the time domain against the moving-load solution."""
import dataclasses

import numpy as np
import pytest

from fmu_track.coupled_ground import coupled_correction
from fmu_track.site import load_site
from fmu_track.track import greens


def lattice(track, omega, kappa, y, harmonics=64):
    """S(y) = (1/d) sum_n e^{-i xi_n y} / P(xi_n) for each kappa, written out plainly."""
    rail, d = track.rail, track.spacing
    ei = rail.complex_bending_stiffness(np.array([omega]))[0]
    xi = kappa[:, None] + 2 * np.pi * np.arange(-harmonics, harmonics + 1)[None, :] / d
    return (np.exp(-1j * xi * y) / (ei * xi**4 - rail.axial_force * xi**2 - rail.mass_per_length * omega**2)).sum(1) / d


def kappas(track, n=4096):
    return 2 * np.pi * (np.arange(n) + 0.5) / (n * track.spacing)


@pytest.mark.parametrize("f", [0.0, 5.0, 50.0, 300.0])
def test_the_bloch_integral_gives_the_exact_greens_function(f):
    """(d / 2 pi) int [S(x - x_s) - K S(-x_s) S(x) / (1 + K S(0))] d kappa = G(x, x_s), the
    transfer-matrix answer, for supports on their own ground."""
    track = load_site("kingston-site1").track()
    omega, kappa = 2 * np.pi * f, kappas(track)
    k = track.support.stiffness(np.array([omega]))[0]
    xs = 0.1
    for x in (0.1, 0.5, 2.0):
        u = lattice(track, omega, kappa, x - xs) - k * lattice(track, omega, kappa, -xs) * lattice(
            track, omega, kappa, x) / (1 + k * lattice(track, omega, kappa, 0.0))
        exact = greens(track, [x], [xs], np.array([omega]))[0, 0, 0]
        assert abs(u.mean() / exact - 1) < 1e-5


class _LatticeGround:
    """Ground whose supports are tied to their neighbours by springs: under a Bloch wave
    e^{-i kappa m d} each seat feels k (1 + 0.4 (1 - cos kappa d)) + i omega c; on its own,
    k + i omega c."""

    rigid = False
    coupled = True

    class table:
        omega_max = 2 * np.pi * 20.0
        band = 2 * np.pi * 26.0

    coupled_band = 2 * np.pi * 26.0

    def impedance(self, omega, xi=None):
        omega = np.asarray(omega, float)
        coupling = 0.0 if xi is None else 0.4 * (1 - np.cos(np.asarray(xi) * 0.61))
        return 6e7 * (1 + coupling) + 1j * omega * 5e5


def test_the_cells_by_fft_equal_the_correction_summed_directly():
    base = load_site("kingston-site1").track()
    track = dataclasses.replace(base, support=dataclasses.replace(base.support, subgrade=_LatticeGround()))
    omega = 2 * np.pi * 8.0
    sources = np.array([0.0, 0.2])
    receivers = sources[:, None] + np.array([-3.1, 0.0, 0.45, 5.0])[None, :]
    got = coupled_correction(track, sources, receivers, [omega])[:, :, 0]
    kappa = kappas(track, 2048)
    chain = track.support
    k_local = chain.stiffness(np.array([omega]))[0]
    k_coupled = chain.stiffness(np.full(kappa.size, omega), kappa)
    s0 = lattice(track, omega, kappa, 0.0, 32)
    weight = (k_coupled - k_local) / ((1 + k_coupled * s0) * (1 + k_local * s0))
    for i, xs in enumerate(sources):
        for j, x in enumerate(receivers[i]):
            want = -(weight * lattice(track, omega, kappa, -xs, 32) * lattice(track, omega, kappa, x, 32)).mean()
            # The module adds the closed-form n^-4 tail of S(0) beyond its harmonics.
            assert abs(got[i, j] - want) <= 1e-6 * abs(want)
    assert np.abs(got).max() > 1e-3 * abs(greens(track, [0.0], [0.0], np.array([omega]))[0, 0, 0])
    # Above the table's band the ground is the local one.
    assert np.all(coupled_correction(track, sources, receivers, [2 * np.pi * 30.0]) == 0)


class _BandLimitedLattice(_LatticeGround):
    """The lattice ground with its coupling fading smoothly into the local ground between
    20 Hz and its band (26 Hz), as the 2.5D ground does: the kernels take the coupling
    below the band only."""

    def impedance(self, omega, xi=None):
        omega = np.asarray(omega, float)
        local = super().impedance(omega)
        if xi is None:
            return local
        s = np.clip((np.abs(omega) - self.table.omega_max) / (self.table.band - self.table.omega_max), 0.0, 1.0)
        return local + (1 - s * s * (3 - 2 * s)) * (super().impedance(omega, xi) - local)


def _support_passage(track, kernel, support: float, speed: float, after: float):
    """A unit load from x = 0 at `speed` over the kernels until `after` m past the support
    at `support` m: the kernels' sleeper displacement and subgrade force there at the end of
    each step, and the moving-load solution's sleeper displacement at the same times."""
    from fmu_track.convolution import Convolution
    from fmu_track.moving_load import moving_loads

    dt = kernel.dt
    conv = Convolution(kernel, 1)
    steps = int((support + after) / (speed * dt))
    t = (np.arange(steps) + 1) * dt
    sleeper, force = np.empty(steps), np.empty(steps)
    for n in range(steps):
        conv.push([1.0], [speed * (n + 0.5) * dt])
        sleeper[n], force[n] = (r[0] for r in conv.responses([support], [("sleeper_displacement", 0),
                                                                          ("subgrade_force", 0)]))
    ref = moving_loads(track, [0.0], [1.0], speed)
    return sleeper, force, np.interp(t - support / speed, ref.time, ref.sleeper)


def test_the_sleepers_on_ground_that_couples_them_follow_the_moving_load():
    """The kernels' sleeper and subgrade-force tables on ground that couples the supports,
    at a support under a constant load moving at 30 m/s, against the moving-load
    solution's sleeper (exact: the chain's ratio on the Bloch wave of each frequency).
    Measured 0.47 % of the peak; a support's own chain ratio times the rail's motion,
    what the tables held before, is 1.5 % off (on Kingston site 1, 10 %: the slow test)."""
    from fmu_track.kernel import build_kernel

    base = load_site("kingston-site1").track()
    track = dataclasses.replace(base, support=dataclasses.replace(base.support, subgrade=_BandLimitedLattice()))
    dt, speed, d = 1e-3, 30.0, base.spacing
    kernel = build_kernel(track, dt, reach=10.0, supports=True)
    support = 60 * d  # passed at 1.22 s, after the kernel's memory and reach have filled
    sleeper, force, want = _support_passage(track, kernel, support, speed, 10.0)
    assert np.abs(sleeper - want).max() < 0.01 * want.max()
    # Over the passage the ground under one support takes an impulse of d / v: by
    # periodicity, the supports' forces add up to the load.
    assert abs(force.sum() * dt * speed / d - 1) < 1e-3


def test_the_default_reach_is_longer_where_the_ground_couples_the_supports():
    """A wheel on ground that couples the supports meets the kernel's far offsets: 30 m by
    default there, 20 m on springs and on the 2.5D ground's local level (figures in
    fmu_track.kernel and docs/site-format.md)."""
    from fmu_track.kernel import COUPLED_REACH, DEFAULT_REACH, default_reach

    coupled = load_site("kingston-site1-fem25d").track()
    local = dataclasses.replace(coupled, support=dataclasses.replace(
        coupled.support, subgrade=dataclasses.replace(coupled.support.subgrade, coupled=False)))
    assert (COUPLED_REACH, DEFAULT_REACH) == (30.0, 20.0)
    assert default_reach(coupled) == COUPLED_REACH
    assert default_reach(local) == default_reach(load_site("kingston-site1").track()) == DEFAULT_REACH


def test_the_support_tables_do_not_depend_on_how_the_kernel_build_is_split(monkeypatch):
    """Soil kernels at the FMU's step are built in groups of source positions, and their
    first window may be too short: both must leave the tables as one pass gives them.
    (A build in groups once handed the next window, and the support tables, only the last
    group's receivers: sleeper sensors on a 2.5D site at 1e-4 s could not be built.)"""
    from fmu_track import kernel as kernels

    base = load_site("kingston-site1").track()
    track = dataclasses.replace(base, support=dataclasses.replace(base.support, subgrade=_BandLimitedLattice()))
    # A first window far too short: the build doubles it several times.
    monkeypatch.setattr(kernels, "_window", lambda *args: 64)
    whole = kernels.build_kernel(track, 1e-3, reach=4.0, supports=True)
    # Groups of a few source positions (of eight) on the longest windows.
    monkeypatch.setattr(kernels, "SPECTRA_BYTES", 3 * 16 * 2 * whole.offsets.size * 4 * 2 * whole.lags)
    split = kernels.build_kernel(track, 1e-3, reach=4.0, supports=True)
    assert split.tables.keys() == whole.tables.keys()
    for name, table in whole.tables.items():
        assert split.tables[name].shape == table.shape, name
        assert np.abs(split.tables[name] - table).max() <= 1e-9 * np.abs(table).max(), name


@pytest.mark.slow
def test_the_coupled_soft_section_follows_the_moving_load_and_carries_its_rayleigh_wave():
    """Kingston site 1 over its swamp, coupled level, causal damping, kernels for 1e-3 s
    reaching 60 m: within 1 % of the frequency domain from 30 m/s to 70 m/s, 70 % of the
    critical speed of a single load on this ground (about 100 m/s).  Nearer to it the
    wheel rides with the ground's waves: the default reach, 20 m, lands 2.8 % high at
    70 m/s and 5.7 % low at 80 m/s, and 60 m still leaves 1.2 % at 80 m/s and 1.5 % at
    85 m/s (docs/site-format.md)."""
    from cosim.studies import kernel_check
    from fmu_track.kernel import build_kernel
    from fmu_track.moving_load import moving_loads

    track = load_site("kingston-site1-fem25d").track()
    dt = 1e-3
    kernel = build_kernel(track, dt, reach=60.0)
    assert kernel.tail_fraction < 1e-5
    assert kernel.memory > 0.5  # the soft ground carries a load's waves for long
    # The response 19.5 m away peaks a Rayleigh-wave travel time after the load: about 84
    # m/s here, the critical speed the site's moving-load sweep finds near 300 km/h.
    i = int(np.argmin(np.abs(kernel.offsets - 19.52)))
    arrival = (np.argmax(np.abs(kernel.tables["displacement"][0, i])) + 1) * dt
    assert 60 < 19.52 / arrival < 110
    for speed in (30.0, 70.0):
        assert kernel_check(track, kernel, speed).largest_difference < 0.01, speed
    # The load alone on this ground: 70 m/s is 70 % of its critical speed.
    sweep = {v: moving_loads(track, [0.0], [1e5], v).deflection.max() for v in (70.0, 95.0, 100.0, 105.0, 110.0)}
    critical = max(sweep, key=sweep.get)
    assert 95.0 <= critical <= 105.0 and sweep[critical] > 1.3 * sweep[70.0]


@pytest.mark.slow
def test_the_track_fmus_default_kernels_on_the_coupled_soft_section_hold_one_percent_to_270_kmh():
    """Kingston site 1 over its swamp, the track FMU's kernels as it builds them by default
    (1e-4 s, 30 m where the ground couples the supports): a constant load within 1 % of
    the frequency domain at 240 km/h, the line's top speed, and at 270 km/h (measured with
    a throwaway script, 2026-12-17: -0.24 %, +0.39 % and -0.33 % at 53.6, 66.7 and 75 m/s,
    +1.8 % at 80 m/s; with 20 m, +0.58 % at 53.6 m/s and +1.12 % at 66.7 m/s).  The kernels
    take 11 minutes unless build/cache holds them (docs/benchmarks.md)."""
    from cosim.fmu_build import track_kernel
    from cosim.studies import kernel_check

    site = load_site("kingston-site1-fem25d")
    kernel, _ = track_kernel(site, 1e-4, False)
    assert kernel.offsets.max() >= 30.0
    for speed in (240 / 3.6, 75.0):
        assert kernel_check(site.track(), kernel, speed).largest_difference < 0.01, speed


@pytest.mark.slow
def test_the_sleeper_and_subgrade_force_sensors_of_the_coupled_soft_section():
    """Kingston site 1 over its swamp, coupled level, kernels with the support tables for
    1e-3 s: at a support under a constant load moving at 30 m/s, the sleeper's peak
    against the moving-load solution's, and the ground's impulse under that support
    against d / v (measured: peak -0.09 %, impulse -3e-5).  With the local chain's ratio
    (the tables before the tenth session) the sleeper was 10 % off over the passage and the
    ground's impulse nearly three times too large: the local ground under one support is far
    stiffer than the coupled one.  Over the history the sleeper departs by up to 3.8 % of
    its peak, 0.1 to 0.3 s before the load arrives, where the rail at the support departs
    by 3.2 % too (the rail under the load keeps within 0.3 %): the fixed receiver, not the
    sleeper tables."""
    from fmu_track.kernel import build_kernel

    track = load_site("kingston-site1-fem25d").track()
    dt, speed, d = 1e-3, 30.0, track.spacing
    kernel = build_kernel(track, dt, reach=20.0, supports=True)  # the figures above are of 20 m
    support = 60 * d
    sleeper, force, want = _support_passage(track, kernel, support, speed, 40.0)
    assert abs(sleeper.max() / want.max() - 1) < 0.01
    assert np.abs(sleeper - want).max() < 0.05 * want.max()
    assert abs(force.sum() * dt * speed / d - 1) < 1e-3
