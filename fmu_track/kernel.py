"""Impulse-response kernels of the track for a piecewise-constant force (DESIGN section 3).

The track is linear and time-invariant in the fixed frame, and periodic with the sleeper
spacing d, so the rail displacement at x_r due to a force at x_s depends on the offset
x_r - x_s, on where the source sits in its bay (x_s mod d) and on the time lag.  A force
held constant over one step [t_k, t_k + dt) (zero-order hold, the FMI input semantics)
gives, at the later sample t_k + m dt, the displacement h_m per newton:

    h_m = u(m dt),   U(omega) = G(omega) (1 - e^{-i omega dt}) / (i omega),

u(t) = 1/(2 pi) int U e^{+i omega t} d omega (conventions in :mod:`fmu_track.fourier`).
This step-invariant kernel is exact for piecewise-constant forces, and since the hold
factor vanishes at every multiple of the sampling frequency, sum_m h_m = G(0) exactly:
the static compliance is kept.  The integral is evaluated on a grid `fold` times finer
than dt, so the frequencies above the Nyquist limit of dt fold back as they should.

The kernel is cut in time after `lags` samples and in space beyond the offsets it keeps,
so that the energy left beyond both cuts is below `tail_tolerance` of the total (1e-5 by
default, half for each cut; `tail_fraction` is what is left), and the remainder of
the static value is put back over the last tenth of the kept samples, so the cut kernel
still sums to G(0).  The response at lag 0 is zero (causality); the band-limited
transform leaves a trace there and before it, which is measured and reported as
`acausal_fraction` and dropped.  A model with hysteretic (rate-independent) damping, as
soils are usually given, is not causal either: its response starts before the load by a
small precursor (the 2.5D ground is made causal by default, Fem25dSubgrade.causal).  The
kernels keep the response after the load; a precursor above ACAUSAL_TOLERANCE of the
energy is refused.

The reach: a wheel moving at v meets the kernel along offset = v x lag.  Near the ground's
wave speeds it rides with the waves, and the far offsets, which hold little of the
kernel's energy, add up: on soft ground near its critical speed the default reach is too
short (docs/site-format.md gives the figures).

Ground that couples the supports (a 2.5D subgrade at the coupled level) enters G through
:func:`fmu_track.coupled_ground.coupled_correction`.
"""
from dataclasses import dataclass

import numpy as np

from .coupled_ground import coupled_correction, coupled_corrections, coupling_band
from .track import Track, greens

# 1e-3 leaves the contact force under a harmonic roughness 1.4 % low at 20 Hz on Kingston
# site 1 (the low frequencies live in the tail); 1e-5 brings it to 1 %, 1e-6 to 0.3 %.
TAIL_TOLERANCE = 1e-5
# Longest transform (samples) tried for the point kernels: 6.5 s at 1e-4 s.
MAX_WINDOW = 2**16
# The raw tables (the samples a kernel may keep, of every offset and source position) must
# fit in memory beside everything else.
MAX_BYTES = 4e9
# Energy before the load (negative times) a kernel may drop.  The causal 2.5D Kingston
# section leaves 1.7e-4 at the local level and 1.4e-3 coupled, which matter little; with
# its hysteretic loss 3.5e-4 and 2.8e-3, and 1.4 to 2.7 % off (docs/site-format.md).
ACAUSAL_TOLERANCE = 1e-2
# Offsets kept each side of the source (m).  On springs 20 m holds what any wheel meets.  On
# ground that couples the supports a moving wheel rides with the ground's waves and meets
# the far offsets (module docstring): a constant load on Kingston site 1 (2.5D) at 1e-4 s
# is 1.1 % off at 66.7 m/s with 20 m, within 0.5 % up to 75 m/s with 30 m, and 1.8 % off at
# 80 m/s (docs/site-format.md).
DEFAULT_REACH = 20.0
COUPLED_REACH = 30.0
# Frequencies solved at once; bounds the memory of the banded solves.
FREQUENCY_CHUNK = 1024
# The spectra of the source positions solved on one stretch may take this much memory.
SPECTRA_BYTES = 1e9
# The inverse transforms of one source position run in chunks of offsets of about this size.
TRANSFORM_BYTES = 2.5e8


# Kernel tables: rail displacement (m/N) and velocity (m/s/N) at any receiver, and, for
# receivers at a support, the sleeper displacement (m/N), sleeper acceleration (m/s^2/N)
# and the force the ballast puts on the subgrade (N/N).
RAIL_TABLES = ("displacement", "velocity")
SUPPORT_TABLES = ("sleeper_displacement", "sleeper_acceleration", "subgrade_force")


@dataclass(frozen=True)
class Kernel:
    """Step-invariant track kernels on a grid of offsets and source positions in the bay.

    `tables[name][p, i, m - 1]` is the response at offset `offsets[i]` (receiver minus
    source, m) at lag m = 1 .. lags, for a unit force held over one step at a source
    `phases[p]` past a sleeper.  `static[p, i]` is the rail's G(0) at that offset, which
    `tables["displacement"]` sums to.  The support tables hold where the receiver is a
    support, offsets[i] + phases[p] a multiple of the spacing; elsewhere they repeat the
    nearest support's entry (see _nearest_support).
    """

    dt: float
    spacing: float
    phases: np.ndarray
    offsets: np.ndarray
    tables: dict
    static: np.ndarray
    tail_fraction: float
    acausal_fraction: float

    @property
    def lags(self) -> int:
        return self.tables["displacement"].shape[2]

    @property
    def memory(self) -> float:
        """Time (s) the kernel remembers a force."""
        return self.lags * self.dt

    @property
    def instantaneous_compliance(self) -> float:
        """Displacement (m/N) at the end of a step of a unit force held over that step at
        the same point, averaged over the bay: the track's answer within one step."""
        return self.compliance_at_lag(1)

    def compliance_at_lag(self, m: int) -> float:
        """Displacement (m/N) m steps after a unit force held over one step began, at the
        same point, averaged over the bay."""
        i = int(np.argmin(np.abs(self.offsets)))
        return float(self.tables["displacement"][:, i, m - 1].mean())

    def save(self, path) -> None:
        arrays = {f"table_{name}": table for name, table in self.tables.items()}
        np.savez(path, dt=self.dt, spacing=self.spacing, phases=self.phases, offsets=self.offsets,
                 static=self.static, tail_fraction=self.tail_fraction,
                 acausal_fraction=self.acausal_fraction, **arrays)

    @classmethod
    def load(cls, path) -> "Kernel":
        with np.load(path) as data:
            tables = {key[6:]: data[key] for key in data.files if key.startswith("table_")}
            return cls(float(data["dt"]), float(data["spacing"]), data["phases"], data["offsets"],
                       tables, data["static"], float(data["tail_fraction"]),
                       float(data["acausal_fraction"]))


def hold_factor(omega: np.ndarray, dt: float) -> np.ndarray:
    """(1 - e^{-i omega dt}) / (i omega): the spectrum of a unit force held over [0, dt)."""
    omega = np.asarray(omega, float)
    out = np.full(omega.shape, dt, dtype=complex)
    nz = omega != 0
    out[nz] = (1 - np.exp(-1j * omega[nz] * dt)) / (1j * omega[nz])
    return out


def _samples(g: np.ndarray, omega: np.ndarray, dt: float, fold: int, n: int, factor) -> np.ndarray:
    """h(m dt), m = 0 .. n - 1, from a spectrum on the rfft grid of n * fold points at
    dt / fold (last axis)."""
    spectrum = g * (factor * hold_factor(omega, dt))
    fine = np.fft.irfft(spectrum, n * fold, axis=-1) * (fold / dt)
    return fine[..., ::fold]


def _lags(energy: np.ndarray, tail_tolerance: float) -> int:
    """The fewest leading lags (of lag 1 on) that leave less than `tail_tolerance` of the
    energy beyond them."""
    below = np.cumsum(energy[::-1])[::-1] / energy.sum() < tail_tolerance
    return int(np.argmax(below)) if below.any() else energy.size


def _window(track: Track, dt: float, fold: int, tail_tolerance: float) -> int:
    """The transform length from the point kernels on a sleeper and at midspan (where the
    pinned-pinned ringing lives): cheap, and it stops an undamped track early."""
    n = 1024
    d = track.spacing
    while True:
        omega = 2 * np.pi * np.fft.rfftfreq(n * fold, dt / fold)
        points = np.array([0.0, d / 2])
        g = np.stack([greens(track, [x], [x], omega)[:, 0, 0] for x in points])
        low = np.flatnonzero(np.abs(omega) < coupling_band(track))
        # One call for both points: the coupled ground's impedances are shared.
        g[:, low] += coupled_correction(track, points, points[:, None], omega[low])[:, 0]
        energy = (_samples(g, omega, dt, fold, n, 1.0) ** 2).sum(axis=0)
        lags = _lags(energy[:n // 2], tail_tolerance / 2)
        if 0 < lags <= n // 2 - n // 8:
            return n
        if n >= MAX_WINDOW:
            raise ValueError(
                f"the track's impulse response still holds more than {tail_tolerance:g} of its energy "
                f"after {n * dt / 2:.2f} s at a step of {dt} s: it is too lightly damped for a "
                "convolution kernel (an undamped rail rings at the pinned-pinned frequency: give "
                "rail.loss_factor, for example 0.02)")
        n *= 2


def restore_static(samples: np.ndarray, static: np.ndarray) -> np.ndarray:
    """The samples (lags on the last axis) with what the cut left off put back smoothly over
    their last tenth, so that they sum to `static`."""
    lags = samples.shape[-1]
    width = max(1, lags // 10)
    ramp = np.zeros(lags)
    ramp[lags - width:] = 1.0 / width
    return samples + (static - samples.sum(axis=-1))[..., None] * ramp


def _fill(raw: dict, energy: np.ndarray, statics: dict, p: int, rows: np.ndarray, coupled: np.ndarray,
          low: np.ndarray, omega: np.ndarray, dt: float, fold: int, n: int, factors: dict, extra: dict) -> None:
    """Source position p's tables from its rail spectra (offsets, omega): the coupled
    ground's correction added below its band, each table's factor applied, and `extra`
    added to a table's rows (name: (rows, spectra over omega[low])).  Only the leading
    samples a kernel may keep are stored, and each table's value at omega = 0 goes into
    `statics`; the displacement's energy over the whole window goes into `energy`.  The
    offsets go through the transform in chunks, so that its temporaries stay small."""
    rows[:, low] += coupled
    keep = next(iter(raw.values())).shape[-1]
    chunk = max(1, int(TRANSFORM_BYTES // (24 * n * fold)))
    for i in range(0, rows.shape[0], chunk):
        part = rows[i:i + chunk]
        for name, table in raw.items():
            spectra = part * factors[name]
            if name in extra:
                at, values = extra[name]
                inside = (at >= i) & (at < i + chunk)
                spectra[np.ix_(at[inside] - i, low)] += values[inside]
            statics[name][p, i:i + chunk] = spectra[:, 0].real
            samples = _samples(spectra, omega, dt, fold, n, 1.0)
            if name == "displacement":
                energy += np.einsum("im,im->m", samples, samples)
            table[p, i:i + chunk] = samples[:, :keep]


def _coupled(track: Track, sources: np.ndarray, offsets: np.ndarray, cells: np.ndarray, omega: np.ndarray,
             supports: bool) -> tuple[np.ndarray, list[dict]]:
    """What ground that couples the supports adds to the rail's spectra of each source
    position and offset, and with `supports`, per source position, to the support tables
    where the receiver is a support (`cells`, the receivers in grid steps, a multiple of
    the phases there): {table name: (offset indices, spectra over omega)}."""
    phases = sources.size
    receivers = sources[:, None] + offsets[None, :]
    if not supports:
        return coupled_correction(track, sources, receivers, omega), [{}] * phases
    at = [np.flatnonzero(row % phases == 0) for row in cells]
    width = max(a.size for a in at)
    # One pass for all source positions: rows padded with their last support, the padding
    # dropped after.
    numbers = np.array([cells[p, np.pad(a, (0, width - a.size), mode="edge")] // phases for p, a in enumerate(at)])
    rail, corr = coupled_corrections(track, sources, receivers, omega, numbers, ("sleeper", "subgrade_force"))
    extra = []
    for p, a in enumerate(at):
        sleeper, force = corr["sleeper"][p, :a.size], corr["subgrade_force"][p, :a.size]
        extra.append({"sleeper_displacement": (a, sleeper), "sleeper_acceleration": (a, -omega**2 * sleeper),
                      "subgrade_force": (a, force)})
    return rail, extra


def default_reach(track: Track) -> float:
    """The kernels' reach (m each side) when none is asked for: COUPLED_REACH where the
    ground couples the supports, DEFAULT_REACH otherwise."""
    return COUPLED_REACH if getattr(track.support.subgrade, "coupled", False) else DEFAULT_REACH


def build_kernel(track: Track, dt: float, phases: int = 8, reach: float | None = None, fold: int = 4,
                 tail_tolerance: float = TAIL_TOLERANCE, supports: bool = False) -> Kernel:
    """Kernels for the communication step `dt` (s) on a grid of d / `phases` in both the
    source position in the bay and the offset, out to where the kernel has died away (at
    most `reach` m each side; default_reach(track) if not given).  `supports` adds the
    sleeper and subgrade-force tables.

    >>> from fmu_track.site import load_site
    >>> k = build_kernel(load_site("kingston-site1").track(), 5e-4, phases=4, reach=4.0)
    >>> bool(np.allclose(k.tables["displacement"].sum(axis=2), k.static))
    True
    """
    if not track.periodic:
        raise ValueError(
            "convolution kernels need a periodic track; this site overrides supports "
            f"{sorted(track.overrides)}"
        )
    if not (dt > 0 and np.isfinite(dt)):
        raise ValueError(f"the step must be a positive number of seconds, got {dt!r}")
    if getattr(track.support.subgrade, "dissertation", False):
        raise ValueError("the subgrade's level is 'dissertation': its ground answers each support as it answers a "
                         "load moving at one speed, so it has no impulse response for a train of any speed history; "
                         "build the track FMU with level = 'local' or 'coupled'")
    reach = default_reach(track) if reach is None else reach
    d = track.spacing
    step = d / phases
    half = int(np.ceil(reach / step))
    sources = np.arange(phases) * step
    offsets = np.arange(-half, half + 1) * step
    cells = np.arange(phases)[:, None] + np.arange(-half, half + 1)[None, :]  # the receivers, in grid steps
    names = RAIL_TABLES + (SUPPORT_TABLES if supports else ())
    n = _window(track, dt, fold, tail_tolerance)
    while True:
        # The transform is periodic: the response after the load is judged on the first
        # half of the window, and the kept lags must end an eighth before its middle, so
        # that what wraps around from beyond it stays negligible.  Only those samples are
        # stored.
        keep = n // 2 - n // 8 + 1
        size = len(names) * phases * offsets.size * keep * 8
        if size > MAX_BYTES:
            raise ValueError(
                f"the kernel tables would take {size / 1e9:.1f} GB ({n} samples of {dt} s, "
                f"{offsets.size} offsets, {phases} source positions); use a longer step or a smaller reach")
        omega = 2 * np.pi * np.fft.rfftfreq(n * fold, dt / fold)
        factors = {"displacement": 1.0, "velocity": 1j * omega}
        if supports:
            ratios = track.support.responses(omega)
            factors["sleeper_displacement"] = ratios["sleeper"]
            factors["sleeper_acceleration"] = -omega**2 * ratios["sleeper"]
            factors["subgrade_force"] = ratios["subgrade_force"]
        raw = {name: np.empty((phases, offsets.size, keep)) for name in names}
        energy = np.zeros(n)
        statics = {name: np.empty((phases, offsets.size)) for name in names}
        # Ground that couples the supports adds its correction below its coupled_band, to
        # the rail and, beyond their local chain's ratio, to the supports.
        low = np.flatnonzero(np.abs(omega) < coupling_band(track))
        coupled, extra = _coupled(track, sources, offsets, cells, omega[low], supports and low.size > 0)
        # Source positions in groups whose spectra fit SPECTRA_BYTES: one stretch serves a
        # group, its elements and banded factorisations shared.
        group = int(max(1, min(phases, SPECTRA_BYTES // (16 * offsets.size * omega.size))))
        for first in range(0, phases, group):
            members = np.arange(first, min(phases, first + group))
            grid = np.round((sources[members, None] + offsets[None, :]) / step).astype(int)
            points, where = np.unique(grid, return_inverse=True)
            where = where.reshape(grid.shape)
            columns = np.concatenate([greens(track, points * step, sources[members], omega[i:i + FREQUENCY_CHUNK])
                                      for i in range(0, omega.size, FREQUENCY_CHUNK)])  # (omega, points, members)
            for j, p in enumerate(members):
                _fill(raw, energy, statics, p, columns[:, where[j], j].T, coupled[p], low, omega, dt, fold, n,
                      factors, extra[p])
            del columns
        # Half the tolerance goes to the time cut, half to the offset cut.
        lags = _lags(energy[:n // 2], tail_tolerance / 2)
        if 0 < lags <= n // 2 - n // 8:
            break
        if n >= MAX_WINDOW:
            raise ValueError(f"the track's impulse response does not decay within {n * dt:.2f} s")
        del raw
        n *= 2
    total = energy.sum()
    tail = energy[lags + 1:n // 2].sum() / total
    acausal = (energy[0] + energy[n - n // 8:].sum()) / total
    if acausal > ACAUSAL_TOLERANCE:
        raise ValueError(
            f"{acausal:.2g} of the kernel's energy comes before the load (the limit is {ACAUSAL_TOLERANCE:g}): "
            "the track model is not causal enough for the time domain (hysteretic damping too large?)")
    tables = {name: raw[name][:, :, 1:lags + 1] for name in names}
    # Offsets beyond which less than the tolerance of the energy lies are dropped.
    by_offset = np.einsum("pim,pim->i", tables["displacement"], tables["displacement"])
    order = np.argsort(np.abs(offsets))
    kept = order[: _lags(by_offset[order], tail_tolerance / 2)]
    lo, hi = kept.min(), kept.max() + 1
    tail += by_offset[np.r_[0:lo, hi:offsets.size]].sum() / total
    tables = {name: table[:, lo:hi] for name, table in tables.items()}
    statics = {name: value[:, lo:hi] for name, value in statics.items()}
    static, offsets, cells = statics["displacement"], offsets[lo:hi], cells[:, lo:hi]
    # The displacement kernel sums to G(0) exactly and the others to their static values
    # (a held force leaves everything at rest, and the subgrade carries the support's share).
    for name, table in tables.items():
        tables[name] = restore_static(table, statics[name])  # rates vanish at 0
    for name in names[len(RAIL_TABLES):]:
        tables[name] = _nearest_support(tables[name], cells)
    return Kernel(dt, d, sources, offsets, tables, static, float(tail), float(acausal))


def _nearest_support(table: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """A support table whose entries with the receiver off a support hold those of the
    support nearest it, with the same source position.  A receiver at a support between
    two grid sources is interpolated from four entries, two of them off a support: with
    these values the interpolation is linear in the source position between the two that
    are at the support (the entries off a support would otherwise carry the local chain's
    ratio at a point of the rail, without the coupled ground's correction).  `cells`: the
    receivers in grid steps, a multiple of the phases at a support."""
    phases, width = cells.shape
    r = cells % phases
    shift = np.where(r <= phases // 2, -r, phases - r)  # offset steps to the nearest support
    column = np.clip(np.arange(width)[None, :] + shift, 0, width - 1)
    return table[np.arange(phases)[:, None], column]
