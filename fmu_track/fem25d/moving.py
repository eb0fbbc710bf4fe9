"""The cross-section under loads moving at constant speed, in the frame of the loads.

A vertical load pattern moving at v along the track with space-frame amplitude A(xi) (N,
per unit wavenumber density; A(-xi) = conj A(xi)) drives each wavenumber xi at the
frequency omega = xi v (fmu_track.fourier).  When the front of the pattern is at x = 0
the section's field is

    u(x) = (1/2 pi) int A(xi) U(xi, xi v) e^{-i xi x} d xi
         = (1/pi) Re int_0^inf A(xi) U(xi, xi v) e^{-i xi x} d xi,

with U the 2.5D response to the unit footprint load; the field is steady in the frame of
the loads, u(x, t) = u(x - v t).  U(xi, xi v) is smooth along the line omega = xi v
(it meets each guided mode once, at a peak as wide as the soil's damping), so it is
solved on a logarithmic grid and interpolated linearly, while A, which oscillates with
the length of the train, is sampled finely, and the product is integrated on the fine
samples.
"""
from concurrent.futures import Executor
from dataclasses import dataclass

import numpy as np

from .executors import solver_map
from .section import Section, solve_point

# Points per decade of the logarithmic solve grid, and its span below the top wavenumber.
PER_DECADE = 50
DECADES = 3.0


@dataclass(frozen=True)
class MovingSolution:
    """The section's responses U(xi_j, xi_j v) on the solve grid."""

    speed: float
    xi: np.ndarray  # (n,) rad/m, from 0 up
    displacements: np.ndarray  # (n, n_dofs) full dof vectors
    stresses: np.ndarray  # (n, n_elements, 6)


def solve_grid(xi_max: float, per_decade: int = PER_DECADE) -> np.ndarray:
    """0, then a logarithmic grid over the `DECADES` decades below `xi_max`."""
    count = int(np.ceil(DECADES * per_decade)) + 1
    return np.concatenate([[0.0], np.geomspace(xi_max * 10**-DECADES, xi_max, count)])


def solve_moving(section: Section, speed: float, xi: np.ndarray, executor: str | Executor | None = "local",
                 progress=lambda it, n: it) -> MovingSolution:
    """U(xi, xi v) at every grid wavenumber, the solves spread over `executor`: a name for
    fmu_track.fem25d.executors.executor_for, a pool already holding this section's model
    (left open, for studies over several speeds), or None (here)."""
    points = [(float(k), float(k * speed)) for k in xi]
    with solver_map(section.model, executor) as run:
        fields = list(progress(run(solve_point, points), len(points)))
    full = section.nodal(np.array(fields))
    stresses = np.array([section.stress(u, k) for u, k in zip(full, xi)])
    return MovingSolution(speed, np.asarray(xi, float), full, stresses)


def snapshot_weights(xi: np.ndarray, forcing, x: np.ndarray, period: float) -> np.ndarray:
    """W (n_x, n_xi) such that u(x_m) = Re(W @ U) for U sampled on the solve grid `xi`.

    `forcing(xi)` gives A on any wavenumbers.  It is sampled every 2 pi / `period` (the
    result repeats with that period in x, so it must exceed the extent of the response),
    U between grid points is linear, and the integral is the trapezoidal rule on the fine
    samples.
    """
    step = 2 * np.pi / period
    fine = np.unique(np.concatenate([np.arange(0.0, xi[-1], step), xi]))
    trap = np.gradient(fine)  # trapezoidal weights on the uneven samples
    trap[0], trap[-1] = 0.5 * (fine[1] - fine[0]), 0.5 * (fine[-1] - fine[-2])
    a = forcing(fine) * trap / np.pi
    # Hat functions of the solve grid at the fine points.
    j = np.clip(np.searchsorted(xi, fine, side="right") - 1, 0, xi.size - 2)
    t = (fine - xi[j]) / (xi[j + 1] - xi[j])
    phase = np.exp(-1j * np.outer(x, fine)) * a[None, :]
    w = np.zeros((x.size, xi.size), dtype=complex)
    for col, frac in ((j, 1 - t), (j + 1, t)):
        np.add.at(w.T, col, (phase * frac[None, :]).T)
    return w
