"""The table of footprint compliances H(xi, omega): one reduced model per wavenumber of a
logarithmic grid, evaluated at any frequency exactly and interpolated across wavenumbers.

The interpolation runs along lines of constant phase speed c = omega / xi: the ridges of
the compliance (omega = c_R xi for the Rayleigh wave, one per guided mode) are such lines,
so along them the compliance is smooth while across them, at fixed omega, it is not.
"""
from concurrent.futures import Executor
from dataclasses import dataclass

import numpy as np

from .executors import solver_map, worker_model
from .model import Model
from .reduced import ReducedSweep, reduce_wavenumber


@dataclass(frozen=True)
class ComplianceTable:
    """H_fem(xi, omega) (m/N per unit wavenumber density) of the 2.5D footprint load.

    Each sweep covers 0 <= omega <= `band` (a margin above `omega_max`, the highest
    frequency the table answers for) so that rays of constant phase speed from a point
    inside the range stay inside the sweeps of its neighbours.  Rays that leave the band
    belong to fast (supersonic) points, far above every ridge, which are interpolated at
    constant frequency instead.
    """

    sweeps: tuple[ReducedSweep, ...]  # ascending xi > 0
    omega_max: float
    band: float

    @property
    def xi(self) -> np.ndarray:
        return np.array([s.xi for s in self.sweeps])

    def __call__(self, xi, omega, causal: bool = False) -> np.ndarray:
        """Compliance at wavenumbers `xi` and frequencies `omega` (broadcast together), of
        the section's hysteretic loss or its `causal` counterpart (ReducedSweep.compliance).

        H is even in xi and H(xi, -omega) = conj H(xi, omega).  Below the first grid
        wavenumber the first rows are used at the same omega (the section cannot tell
        longer waves apart).  Above the last wavenumber or the band the compliance is
        carried along its ray by self-similarity, H(xi, omega) = s H(xi / s, omega / s)
        with s = xi_ref / xi: exact for a homogeneous half-space, and at such short waves
        only the top of the section responds.
        """
        xi, omega = np.broadcast_arrays(np.abs(np.asarray(xi, float)), np.asarray(omega, float))
        w = np.abs(omega)
        table_xi = self.xi
        scale = np.minimum(1.0, table_xi[-1] / np.maximum(xi, 1e-300))
        scale = scale * np.minimum(1.0, self.band / np.maximum(w * scale, 1e-300))
        xi, w = xi * scale, w * scale
        grid = np.log(table_xi)
        n = grid.size
        stencil = min(4, n)
        lx = np.log(np.maximum(xi, table_xi[0]))
        speed = w / np.maximum(xi, 1e-300)
        i = np.clip(np.searchsorted(grid, lx) - 2, 0, n - stencil)
        # Along rays where the stencil's rays stay in the band, sliding the stencil down
        # by up to one row at the band's top.  Elsewhere (fast, supersonic points, and
        # points in the band's margin whose rays leave it) at constant frequency, between
        # the two rows around the point: weights in [0, 1] keep a passive compliance
        # passive, where a wider stencil across a ridge overshoots into an active one.
        slide = (speed * table_xi[i + stencil - 1] > self.band) & (i > 0)
        i = np.where(slide, i - 1, i)
        ray = (xi >= table_xi[0]) & (speed * table_xi[i + stencil - 1] <= self.band)
        rows, weights, freqs = [], [], []
        for j in range(stencil):
            row = i + j
            weight = np.ones(xi.shape)
            for k in range(stencil):
                if k != j:
                    weight *= (lx - grid[i + k]) / (grid[row] - grid[i + k])
            rows.append(row[ray])
            weights.append(weight[ray])
            freqs.append(speed[ray] * table_xi[row[ray]])
        below = np.clip(np.searchsorted(grid, lx[~ray]) - 1, 0, n - 2) if n > 1 else np.zeros((~ray).sum(), int)
        t = np.clip((lx[~ray] - grid[below]) / (grid[np.minimum(below + 1, n - 1)] - grid[below] + 1e-300), 0.0, 1.0)
        for row, weight in ((below, 1 - t), (np.minimum(below + 1, n - 1), t)):
            rows.append(row)
            weights.append(weight)
            freqs.append(w[~ray])
        flat = np.zeros(ray.sum() * stencil + 2 * (~ray).sum(), dtype=complex)
        where = np.concatenate([np.flatnonzero(ray)] * stencil + [np.flatnonzero(~ray)] * 2)
        row, weight, wk = np.concatenate(rows), np.concatenate(weights), np.minimum(np.concatenate(freqs), self.band)
        for r in np.unique(row):
            sel = row == r
            flat[sel] = weight[sel] * self.sweeps[r].compliance(wk[sel], causal)
        out = np.bincount(where, flat.real, xi.size) + 1j * np.bincount(where, flat.imag, xi.size)
        out = out.reshape(xi.shape)
        out *= scale
        return np.where(omega < 0, out.conj(), out)


def wavenumber_grid(xi_min: float, xi_max: float, per_decade: int) -> np.ndarray:
    """Logarithmic wavenumber grid (rad/m), `per_decade` points per decade."""
    count = int(np.ceil(np.log10(xi_max / xi_min) * per_decade)) + 1
    return np.geomspace(xi_min, xi_max, count)


def _reduce(args) -> ReducedSweep:
    xi, band, tol = args
    return reduce_wavenumber(worker_model(), xi, band, tol=tol)


# Sweeps reach this far above the table's highest frequency (see ComplianceTable).
BAND_MARGIN = 1.3


def build_table(model: Model, xi: np.ndarray, omega_max: float, tol: float = 1e-3,
                executor: Executor | None = None, progress=lambda it, n: it) -> ComplianceTable:
    """Reduce every wavenumber of the grid, through `executor` (whose workers hold the
    model, see :func:`fmu_track.fem25d.executors.local_executor`) or here."""
    band = BAND_MARGIN * omega_max
    tasks = [(float(x), band, tol) for x in xi]
    with solver_map(model, executor) as run:
        results = list(progress(run(_reduce, tasks), len(tasks)))
    return ComplianceTable(tuple(results), float(omega_max), band)
