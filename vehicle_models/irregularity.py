"""Vertical rail irregularity r(x): synthetic profiles from the FRA track-class spectra,
measured profiles from CSV files, and harmonic profiles (DESIGN section 2.6).

r (m) is the depth of the rail surface below its nominal level, positive DOWNWARD like every
displacement in the project: a dip has r > 0 and reduces the wheel-rail compression
delta = z_wheel - u_rail - r (vehicle_models.contact).  x (m) runs along the track.

Spectra are ONE-SIDED in the spatial angular frequency Omega (rad/m, Omega = 2 pi / wavelength):
the variance of r is the integral of S_v(Omega) over Omega > 0 only.
"""
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# FRA track-class vertical profile spectrum S_v = k A_v Omega_c^2 / (Omega^2 (Omega^2 + Omega_c^2))
# in m^2/(rad/m), with A_v in m^2 rad/m: the usual table gives A_v in cm^2 rad/m and S_v in
# cm^2/(rad/m), so its values are multiplied by 1e-4 here.  k, Omega_c and A_v as DESIGN
# section 10 quotes them (the original FRA report was not at hand to check k).  Class 6 is
# the best track.
FRA_K = 0.25
FRA_OMEGA_C = 0.8245  # rad/m
FRA_A_V = {1: 1.2107e-4, 2: 1.0181e-4, 3: 0.6816e-4, 4: 0.5376e-4, 5: 0.2095e-4, 6: 0.0339e-4}


class IrregularityError(ValueError):
    """A profile that cannot be built, read or evaluated, with the reason."""


@dataclass(frozen=True, eq=False)
class Irregularity:
    """A rail irregularity profile: r (m, positive downward) at increasing positions x (m).

    >>> p = harmonic(1e-3, 2.0, length=10.0)
    >>> round(float(p.at(0.5)), 6), round(float(p.at(1.0)), 6)   # quarter and half wavelength
    (0.0, -0.001)
    """

    x: np.ndarray
    r: np.ndarray
    source: str = ""

    def __post_init__(self):
        x, r = (np.array(a, dtype=float) for a in (self.x, self.r))
        name = self.source or "profile"
        if x.ndim != 1 or x.shape != r.shape or len(x) < 2:
            raise IrregularityError(f"{name}: x and r must be 1-D arrays of the same length, at least 2")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(r)) and np.all(np.diff(x) > 0)):
            raise IrregularityError(f"{name}: x must increase strictly and x, r be finite")
        # The fields are read-only views; np.interp gets the writable arrays under them, as
        # it copies a read-only table whole at every call (190 us for a 40,000-point profile).
        object.__setattr__(self, "_table", (x, r))
        for field, a in (("x", x), ("r", r)):
            view = a.view()
            view.setflags(write=False)
            object.__setattr__(self, field, view)

    def at(self, x):
        """r at positions x (m) by linear interpolation.  A position outside the profile,
        x[0] to x[-1], raises IrregularityError: a profile is data, and extending it by
        zeros or by repetition would be an invisible choice about the track."""
        where = np.asarray(x, dtype=float)
        low, high = float(self.x[0]), float(self.x[-1])
        # The quick test first, on a list: a vehicle calls this every step.  NaN fails it.
        if not all(low <= v <= high for v in where.ravel().tolist()):
            outside = (where < low) | (where > high) | ~np.isfinite(where)
            first = where[outside].flat[0]
            raise IrregularityError(f"{self.source or 'profile'}: x = {float(first):g} m is outside the profile, "
                                    f"{low:g} to {high:g} m ({np.count_nonzero(outside)} position(s) outside)")
        return np.interp(where, *self._table)


@dataclass(frozen=True, eq=False)
class RailIrregularity:
    """What the wheels meet: a profile times `scale` (none if profile is None) plus a
    harmonic roughness amplitude cos(2 pi x / wavelength), r in m positive downward, x in m.
    The vehicle's compiled step evaluates it from these fields, without calling back.

    >>> rail = RailIrregularity(harmonic(1e-3, 2.0, length=10.0), scale=0.5, amplitude=1e-4, wavelength=0.1)
    >>> round(float(rail.at(1.0)), 7)   # half the profile's -1 mm plus the full roughness
    -0.0004
    """

    profile: Irregularity | None = None
    scale: float = 1.0
    amplitude: float = 0.0
    wavelength: float = 1.0

    def __post_init__(self):
        if self.profile is not None and not isinstance(self.profile, Irregularity):
            raise IrregularityError(f"profile = {self.profile!r}: must be an Irregularity or None")
        for name in ("scale", "amplitude", "wavelength"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise IrregularityError(f"{name} = {value!r}: must be a finite number")
        if self.wavelength <= 0:
            raise IrregularityError(f"wavelength = {self.wavelength!r} m: must be > 0")

    @property
    def wavenumber(self) -> float:
        return 2 * math.pi / self.wavelength

    @property
    def profile_table(self) -> tuple[np.ndarray, np.ndarray]:
        """The profile's (x, r) as a compiled loop takes them (writable arrays, not to be
        written), or two empty arrays without a profile."""
        return self.profile._table if self.profile is not None else (np.zeros(0), np.zeros(0))

    def at(self, x):
        """r at positions x (m); outside the profile an IrregularityError, as Irregularity.at."""
        r = self.amplitude * np.cos(self.wavenumber * np.asarray(x, dtype=float))
        return r if self.profile is None else self.scale * self.profile.at(x) + r


def fra_spectrum(omega_spatial, track_class: int):
    """One-sided FRA vertical profile PSD S_v(Omega) in m^2/(rad/m), Omega in rad/m (> 0).

    >>> bool(np.isclose(fra_spectrum(FRA_OMEGA_C, 6), 0.25 * 0.0339e-4 / (2 * FRA_OMEGA_C ** 2)))
    True
    >>> fra_spectrum(np.array([0.1, 1.0]), 1).round(7).tolist()   # m^2/(rad/m), class 1
    [0.0029829, 1.22e-05]
    """
    a_v = _class(track_class)
    omega = np.asarray(omega_spatial, dtype=float)
    if np.any(omega <= 0):
        raise IrregularityError("omega_spatial: must be > 0 rad/m; the spectrum is infinite at 0")
    return FRA_K * a_v * FRA_OMEGA_C ** 2 / (omega ** 2 * (omega ** 2 + FRA_OMEGA_C ** 2))


def _class(track_class) -> float:
    if isinstance(track_class, bool) or track_class not in FRA_A_V:
        raise IrregularityError(f"track_class = {track_class!r}: must be an FRA class 1 to 6 (6 is the best track)")
    return FRA_A_V[track_class]


def synthesize(track_class: int, length: float, dx: float, seed: int,
               wavelength_range: tuple[float, float] = (1.0, 100.0)) -> Irregularity:
    """A random profile of the FRA class over 0 <= x <= length, sampled every dx or a little
    less (so that a whole number of steps fits), with the spectrum's content between the two
    wavelengths (m) of wavelength_range, by the sum of harmonics with random phases:

        r(x) = sum_n sqrt(2 S_v(Omega_n) dOmega) cos(Omega_n x + phi_n),  Omega_n = n dOmega,

    dOmega = 2 pi / length, phi_n uniform on [0, 2 pi) from numpy's default_rng(seed).  Each
    harmonic carries the variance S_v dOmega of its band, so the profile's variance is the
    integral of the one-sided PSD over the band.  The harmonics are whole periods on the
    length, so the sum is done by one inverse FFT, and the profile is periodic: r(length) = r(0).
    The same arguments give the same profile; changing length or dx changes the harmonics
    and so the profile.

    >>> p = synthesize(6, length=1000.0, dx=0.25, seed=1)
    >>> len(p.x), float(p.x[-1]), bool(np.all(p.r == synthesize(6, 1000.0, 0.25, seed=1).r))
    (4001, 1000.0, True)
    """
    _class(track_class)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise IrregularityError(f"seed = {seed!r}: must be an integer; the profile is reproducible from it")
    if not all(_positive(v) for v in (length, dx)):
        raise IrregularityError(f"length = {length!r} m, dx = {dx!r} m: both must be numbers > 0")
    shortest, longest = (float(w) for w in wavelength_range)
    if not 0 < shortest < longest <= length:
        raise IrregularityError(f"wavelength_range = {wavelength_range!r} m: must be (shortest, longest) with "
                                f"0 < shortest < longest <= length ({length:g} m)")
    steps = math.ceil(length / dx - 1e-9)
    if shortest <= 2 * length / steps:
        raise IrregularityError(f"wavelength_range = {wavelength_range!r} m: the shortest wavelength needs "
                                f"dx < {shortest / 2:g} m (more than two samples per wavelength); dx = {dx!r} m")
    d_omega = 2 * np.pi / length
    # Every harmonic below the Nyquist one draws its phase, in or out of the band, so a
    # narrower band with the same seed gives the same profile, filtered.
    n = np.arange(1, (steps - 1) // 2 + 1)
    omega = n * d_omega
    phase = np.random.default_rng(seed).uniform(0.0, 2 * np.pi, len(n))
    band = (omega >= 2 * np.pi / longest * (1 - 1e-12)) & (omega <= 2 * np.pi / shortest * (1 + 1e-12))
    amplitude = np.sqrt(2 * fra_spectrum(omega, track_class) * d_omega)
    coefficients = np.zeros(steps // 2 + 1, dtype=complex)
    coefficients[n] = np.where(band, amplitude * np.exp(1j * phase), 0.0)
    # irfft(c, N)[k] = (1/N) (c_0 + 2 sum_n Re(c_n e^{2 pi i n k / N})): scale by N / 2.
    r = np.fft.irfft(coefficients * (steps / 2), steps)
    x = np.linspace(0.0, length, steps + 1)
    return Irregularity(x, np.append(r, r[0]), f"FRA class {track_class}, seed {seed}")


def harmonic(amplitude: float, wavelength: float, length: float | None = None, dx: float | None = None) -> Irregularity:
    """r(x) = amplitude cos(2 pi x / wavelength) over 0 <= x <= length (default one
    wavelength), sampled every dx (default wavelength / 100, which keeps the linear
    interpolation of at() within 0.05 % of the amplitude).  At x = 0 the rail is `amplitude`
    below its nominal level.

    >>> p = harmonic(2e-4, 0.05, length=1.0)
    >>> float(p.at(0.0)), float(p.at(0.025)), float(p.x[-1])
    (0.0002, -0.0002, 1.0)
    """
    length = wavelength if length is None else length
    dx = wavelength / 100 if dx is None else dx
    if not all(_positive(v) for v in (wavelength, length, dx)):
        raise IrregularityError(f"wavelength = {wavelength!r}, length = {length!r}, dx = {dx!r} m: must be numbers > 0")
    x = np.linspace(0.0, length, math.ceil(length / dx - 1e-9) + 1)
    return Irregularity(x, amplitude * np.cos(2 * np.pi * x / wavelength), f"harmonic {amplitude:g} m, {wavelength:g} m")


def _positive(value) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value) and value > 0


HEADER = "x_m,r_m"


def load_profile(path) -> Irregularity:
    """Read a measured profile from a CSV file: the header line `x_m,r_m`, then one
    `x,r` pair per line (m; r positive downward), x strictly increasing.  Blank lines and
    lines starting with '#' are skipped.

    >>> import tempfile, os
    >>> f = tempfile.NamedTemporaryFile("w", suffix=".csv", delete=False)
    >>> _ = f.write("# rail 1, site 1\\nx_m,r_m\\n0.0,0.0\\n0.5,1e-4\\n1.0,0.0\\n"); f.close()
    >>> float(load_profile(f.name).at(0.25)); os.unlink(f.name)
    5e-05
    """
    path = Path(path)
    if not path.is_file():
        raise IrregularityError(f"{path}: no such profile file")
    try:
        lines = path.read_text(encoding="utf-8-sig").splitlines()  # -sig: spreadsheets write a BOM
    except UnicodeDecodeError as exc:
        raise IrregularityError(f"{path}: not a text file: {exc}") from None
    rows = [(i, line.strip()) for i, line in enumerate(lines, start=1) if line.strip() and not line.lstrip().startswith("#")]
    if not rows or rows[0][1].replace(" ", "") != HEADER:
        found = rows[0][1] if rows else ""
        raise IrregularityError(f"{path}: line {rows[0][0] if rows else 1}: header {found!r}: must be '{HEADER}'")
    x, r = [], []
    for number, line in rows[1:]:
        fields = line.split(",")
        if len(fields) != 2:
            raise IrregularityError(f"{path}: line {number}: {line!r}: must be two numbers, x_m,r_m")
        values = []
        for name, text in zip(("x_m", "r_m"), fields):
            try:
                value = float(text)
            except ValueError:
                value = math.nan
            if not math.isfinite(value):
                raise IrregularityError(f"{path}: line {number}: {name} = {text.strip()!r}: must be a finite number (m)")
            values.append(value)
        if x and values[0] <= x[-1]:
            raise IrregularityError(f"{path}: line {number}: x_m = {values[0]!r}: must be greater than the x_m "
                                    f"before it ({x[-1]!r}); x must increase strictly")
        x.append(values[0])
        r.append(values[1])
    if len(x) < 2:
        raise IrregularityError(f"{path}: {len(x)} data line(s): a profile needs at least 2 points")
    return Irregularity(np.array(x), np.array(r), str(path))
