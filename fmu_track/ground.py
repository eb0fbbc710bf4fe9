"""The ground around a passing train (dissertation Fig. 4-17 to 4-20): the 2.5D section
driven by the subgrade forces of the periodic track, in the frame of the train.

Under constant axle loads at speed v every support force is that of support 0, delayed:
Q_m(omega) = Q_0(omega) e^{-i xi_0 m d}, xi_0 = omega / v.  Poisson's formula turns the
sum of the supports' fields into (Q_0 / d) sum_k s_k U(xi_0 + 2 pi k / d, omega), s the
footprint factor sinc(xi w / 2 pi) along the track.  Only k = 0 is kept: the interface
spreads each force over the bay (w = d at Kingston), where s vanishes at every
xi = 2 pi k / d, so the other terms are a few per cent under the footprint and decay as
e^{-2 pi |k| z / d} away from it.  The loads then move as the amplitude
A(xi) = (v / d) Q_0(xi v) s(xi) (fmu_track.fem25d.moving).
"""
import sys
import time
from concurrent.futures import Executor
from dataclasses import dataclass

import numpy as np

from .fem25d.executors import executor_for
from .fem25d.mesh import build_mesh
from .fem25d.model import assemble
from .fem25d.moving import snapshot_weights, solve_grid, solve_moving
from .fem25d.section import Section
from .fem25d.subgrade import Fem25dSubgrade, progress_bar
from .moving_load import unit_load_with_supports
from .track import Track

# m of ground ahead of the front axle and behind the last one in the snapshot.
MARGIN = 60.0
SNAPSHOT_STEP = 0.5  # m


def subgrade_force_spectrum(track: Track, axle_offsets, wheel_loads, speed: float, omega) -> np.ndarray:
    """Q_0(omega) (N s, downward): the force of the ballast on the ground under support 0
    while the train passes, the front axle over it at t = 0."""
    omega = np.asarray(omega, float)
    offsets, loads = np.asarray(axle_offsets, float), np.asarray(wheel_loads, float)
    train = np.exp(-1j * np.outer(omega, offsets) / speed) @ loads
    unit, chain = unit_load_with_supports(track, np.array([0.0]), omega, speed)
    return unit[0] * train * chain["subgrade_force"]


@dataclass(frozen=True)
class GroundPassage:
    """The section at the moment the front axle is over support 0; the train runs toward
    +x, so the ground ahead of it is at x > 0 and its axles at x = -offset.  The field is
    steady in the train's frame: a point at x sees at time t what the snapshot has at
    x - v t."""

    speed: float  # m/s
    x: np.ndarray  # (n_x,) m
    surface_y: np.ndarray  # (n_s,) m from the centreline, the exposed top of the section
    surface_z: np.ndarray  # (n_s,) m, depth of that top below the interface
    surface: np.ndarray  # (n_x, n_s) vertical displacement, m, downward
    front_surface: np.ndarray  # (n_x, n_s) the same under the front axle alone
    centres: np.ndarray  # (n_e, 2) element centres (y, z), m
    vertical_stress: np.ndarray  # (n_x, n_e) vertical normal stress, Pa, compression positive
    cut_fraction: float  # share of the forcing's energy above the solved wavenumbers
    axle_offsets: np.ndarray

    def arrival_times(self, threshold: float = 0.5) -> np.ndarray:
        """Wave-front arrival time (s) at each surface point beside x = 0, relative to the
        front axle passing x = 0 (negative: before it): when the vertical displacement under
        the front axle alone first reaches `threshold` of its peak.  The front axle alone,
        because under the whole train a far point keeps rising while the cars pass, which
        is superposition, not a wave front."""
        # Time runs against x: walk from the ground farthest ahead toward the train.
        xs = self.x[::-1]
        share = np.abs(self.front_surface[::-1]) / np.abs(self.front_surface).max(axis=0)
        first = np.argmax(share >= threshold, axis=0)
        cols = np.arange(share.shape[1])
        before = np.maximum(first - 1, 0)
        lo, hi = share[before, cols], share[first, cols]
        frac = np.where(hi > lo, (threshold - lo) / np.where(hi > lo, hi - lo, 1.0), 0.0)
        crossing = xs[before] + np.clip(frac, 0.0, 1.0) * (xs[first] - xs[before])
        return -crossing / self.speed

    def peak_stress(self) -> np.ndarray:
        """Largest vertical compressive stress (Pa) over the passage in each element."""
        return self.vertical_stress.max(axis=0)


def section_pool(sub: Fem25dSubgrade, executor: str | None = "local") -> Executor:
    """A pool whose workers hold the section of `sub`, for passages at several speeds
    (starting one costs seconds); the caller shuts it down."""
    return executor_for(assemble(build_mesh(list(sub.layers), sub.footprint_length, sub.spec, sub.blocks)), executor)


def ground_passage(track: Track, axle_offsets, wheel_loads, speed: float, executor: str | Executor | None = "local",
                   log=sys.stderr) -> GroundPassage:
    """The section's field under the train at `speed` (m/s): one solve per wavenumber of
    the grid up to the section's band (table band / v, at most the table's xi_max), on
    `executor` (see fmu_track.fem25d.moving.solve_moving; `section_pool` opens one pool for
    several speeds)."""
    sub = track.support.subgrade
    if not isinstance(sub, Fem25dSubgrade):
        raise ValueError("the ground around the train needs a 2.5D subgrade ([subgrade] type = \"fem25d\")")
    if not track.periodic:
        raise ValueError(f"the ground passage needs a periodic track; this site overrides supports {sorted(track.overrides)}")
    if not speed > 0:
        raise ValueError(f"speed must be positive, got {speed!r} m/s")
    start = time.perf_counter()
    offsets, loads = np.asarray(axle_offsets, float), np.asarray(wheel_loads, float)
    d, w = track.spacing, sub.footprint_width
    band = sub.table.band
    xi_max = min(sub.xi_max, band / speed)

    def forcing(xi, axles=slice(None)):
        q0 = subgrade_force_spectrum(track, offsets[axles], loads[axles], speed, xi * speed)
        return speed / d * q0 * np.sinc(xi * w / (2 * np.pi))

    mesh = build_mesh(list(sub.layers), sub.footprint_length, sub.spec, sub.blocks)
    section = Section.of(assemble(mesh))
    xi = solve_grid(xi_max)
    print(f"ground: {speed * 3.6:.0f} km/h, {xi.size} solves of {section.model.size} unknowns up to "
          f"{xi_max:.3g} rad/m ({xi_max * speed / (2 * np.pi):.3g} Hz)", file=log)
    solution = solve_moving(section, speed, xi, executor, progress=lambda it, n: progress_bar(it, n, log, "solves"))
    x = np.arange(-offsets.max() - MARGIN, MARGIN + SNAPSHOT_STEP / 2, SNAPSHOT_STEP)
    span = x[-1] - x[0]
    weights = snapshot_weights(xi, forcing, x, period=8 * span)
    top = mesh.exposed_top()
    # The modelled ground only: beyond half_width lie the absorbing layers.
    top = top[mesh.nodes[top, 0] <= sub.spec.half_width + 1e-9]
    surface = (weights @ solution.displacements[:, 3 * top + 2]).real
    front = snapshot_weights(xi, lambda k: forcing(k, slice(0, 1)), x, period=8 * span)
    front_surface = (front @ solution.displacements[:, 3 * top + 2]).real
    # Compression positive: sigma_zz is tension positive.
    stress = -(weights @ solution.stresses[:, :, 2]).real
    centres = mesh.nodes[mesh.elements].mean(axis=1)
    # How much of the forcing lies above the solved band (checked to four times it).
    probe = np.linspace(0.0, 4 * xi_max, 4001)
    energy = np.abs(forcing(probe)) ** 2
    cut = float(energy[probe > xi_max].sum() / energy.sum())
    print(f"ground: done in {time.perf_counter() - start:.1f} s; forcing above the band {100 * cut:.2g} %", file=log)
    return GroundPassage(speed, x, mesh.nodes[top, 0], mesh.nodes[top, 1], surface, front_surface, centres, stress, cut,
                         offsets)

