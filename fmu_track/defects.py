"""Local defects (hanging ties, soft spots) in the time domain, as fixed sources (DESIGN 3).

A track whose supports M differ from the baseline (`Track.overrides`) is the periodic
track plus, at each x_m, a force on the rail: the baseline support pushes up with K u_m,
the real one with K_m u_m, so the rail feels f_m = -(K_m - K) u_m in addition.  Solving
for the rail motion at the defects (Dyson's equation) gives, in terms of the periodic
track's response u0 to the wheels alone,

    f = -T u0,   T = (I + dK G_MM)^-1 dK,   dK = diag(K_m - K),

G_MM the periodic Green's function between the defects.  So the fixed forces follow from
the wheel forces by a convolution of their own, with the kernel of -T G(x_M, x_s):

    f_m(step n) = sum_j sum_k q_m(x_j(t_k), n - k) F_j(t_k),

where q is the mean over a step of the response to a force held over a step (the mean,
not the end value, because f is then held over the step as a force of the periodic
kernels, which is accurate to second order in the step).  The wheels' forces reach the
fixed forces within the same step (q at lag 0 is the mean over the step of a force
that started at its beginning).  The periodic kernels then carry wheels and fixed forces
alike; the time domain is checked against the exact Green's function of the defective
track (:func:`fmu_track.track.greens` with the overrides) in the tests.

A sensor on a defect's own sleeper needs that support's chain: its sleeper displacement,
acceleration and subgrade force come from the rail motion at the defect, (I + G_MM dK)^-1 u0,
in tables of their own.

The table of q is over absolute source positions (a grid of d / phases around the
defects, out to the periodic kernel's reach), stored in the layout of a Kernel with one
"phase" and that grid's step as its spacing, so that the convolution engine sums it as
it sums any kernel: the receiver of table `defect_m` is the defect x_m.
"""
import dataclasses

import numpy as np

from .coupled_ground import coupling_band
from .kernel import Kernel, _samples, hold_factor, restore_static
from .track import Track, greens

FOLD = 4
# Energy of the defects' own kernels beyond the periodic kernels' memory: a hanging tie on
# Kingston site 1 leaves 8e-6.
TAIL_LIMIT = 1e-3


def baseline(track: Track) -> Track:
    """The periodic track the defects sit on."""
    return dataclasses.replace(track, overrides={})


def defect_supports(track: Track) -> np.ndarray:
    """The indices of the supports that differ from the baseline, in order."""
    return np.array(sorted(track.overrides), dtype=int)


def build_defect_kernel(track: Track, kernel: Kernel, supports: bool = False) -> Kernel:
    """The fixed-force kernels of the track's defects, for the periodic `kernel` of its
    baseline, in the Kernel layout with one phase: `tables["defect_<k>"][0, i, m - 1]` is
    the mean force (N per N, downward on the rail) at the k-th defect over step m after a
    unit force began, held over one step, at the source x_k - offsets[i].  `supports` adds,
    for the k-th defect's own support, "sleeper_displacement_<k>", "sleeper_acceleration_<k>"
    and "subgrade_force_<k>" at the end of step m (its chain's responses to the rail motion
    there, which the periodic kernels' support tables, of the baseline chain, do not give)."""
    defects = defect_supports(track)
    if defects.size == 0:
        raise ValueError("the track has no defects (no [[override]] in its site)")
    base = baseline(track)
    if coupling_band(base) > 0:
        raise ValueError("defects on ground that couples the supports (a 2.5D subgrade at the coupled level) are not "
                         "modelled in the time domain: their change of impedance is not local; use level = 'local'")
    if not np.isclose(kernel.spacing, track.spacing):
        raise ValueError(f"the kernel is for a spacing of {kernel.spacing} m, the track has {track.spacing} m")
    d, dt, lags = track.spacing, kernel.dt, kernel.lags
    step = d / kernel.phases.size
    reach = float(np.abs(kernel.offsets).max())
    x_m = defects * d
    # Source positions, in cells of `step`, out to the reach beyond the outermost defects.
    cells = np.arange(int(np.floor((x_m.min() - reach) / step)), int(np.ceil((x_m.max() + reach) / step)) + 1)
    sources = cells * step
    n = 1 << int(np.ceil(np.log2(max(8 * lags / 3, 1024))))
    omega = 2 * np.pi * np.fft.rfftfreq(n * FOLD, dt / FOLD)
    delta = np.stack([track.chain(int(m)).stiffness(omega) for m in defects], axis=1) - base.support.stiffness(omega)[:, None]
    g_mm = greens(base, x_m, x_m, omega)  # (omega, M, M)
    g_ms = np.swapaxes(greens(base, sources, x_m, omega), 1, 2)  # reciprocity: G(x_m, x_s) = G(x_s, x_m)
    eye = np.eye(defects.size)[None]
    t = np.linalg.solve(eye + delta[:, :, None] * g_mm, delta[:, :, None] * eye)
    spectra = {"defect": (np.moveaxis(-t @ g_ms, 0, -1), hold_factor(omega, dt) / dt)}  # the mean over the step
    if supports:
        # The rail at the defects themselves, u_M = (I + G_MM dK)^-1 G_MS u, and their chains on it.
        rail = np.moveaxis(np.linalg.solve(eye + g_mm * delta[:, None, :], g_ms), 0, -1)  # (M, sources, omega)
        ratios = [track.chain(int(m)).responses(omega) for m in defects]
        sleeper = np.stack([r["sleeper"] for r in ratios])[:, None, :] * rail
        spectra["sleeper_displacement"] = (sleeper, 1.0)
        spectra["sleeper_acceleration"] = (sleeper, -omega**2)
        spectra["subgrade_force"] = (np.stack([r["subgrade_force"] for r in ratios])[:, None, :] * rail, 1.0)
    # Offsets (receiver x_m minus source) on one grid for every defect: each table is
    # read only at its own receiver, where the offsets it needs are x_m - sources.
    lo = int(defects.min() * kernel.phases.size - cells.max())
    hi = int(defects.max() * kernel.phases.size - cells.min())
    offsets = np.arange(lo, hi + 1) * step
    tables, tail = {}, 0.0
    for name, (spectrum, factor) in spectra.items():
        samples, beyond = _cut(spectrum, omega, dt, n, lags, factor)
        tail = max(tail, beyond)
        for k, m in enumerate(defects):
            table = np.zeros((1, offsets.size, lags))
            table[0, m * kernel.phases.size - cells - lo] = samples[k]  # at each source's offset
            tables[f"{name}_{k}"] = table
    if tail > TAIL_LIMIT:
        raise ValueError(f"the defects' response holds {tail:.2g} of its energy beyond the {kernel.memory:.3f} s the "
                         f"periodic kernels remember (the limit is {TAIL_LIMIT:g}): the overridden supports ring "
                         "longer than the track; give them some damping")
    return Kernel(dt, step, np.zeros(1), offsets, tables, np.zeros((1, offsets.size)), tail, kernel.acausal_fraction)


def _cut(spectrum: np.ndarray, omega: np.ndarray, dt: float, n: int, lags: int, factor) -> tuple[np.ndarray, float]:
    """Samples 1 .. lags of a spectrum (last axis) for a force held over one step, what is
    left beyond them put back over the last tenth as in the periodic kernels, so that they
    sum to the static value; and the fraction of the energy after the load beyond them."""
    full = _samples(spectrum, omega, dt, FOLD, n, factor)
    energy = (full[..., 1:n // 2] ** 2).sum(axis=tuple(range(full.ndim - 1)))
    static = (spectrum[..., 0] * np.atleast_1d(factor)[0]).real
    return restore_static(full[..., 1:lags + 1], static), float(energy[lags:].sum() / energy.sum())
