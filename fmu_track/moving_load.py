"""Constant axle loads moving at constant speed on the periodic track (dissertation eq. 3-19).

In the wavenumber-frequency domain the rail equation with periodic point supports reads

    P(xi) u(xi, omega) = f(xi, omega) - (K(omega) / d) sum_n u(xi + 2 pi n / d, omega),
    P(xi) = EI xi^4 - N xi^2 - m omega^2,

(Poisson's formula, conventions in :mod:`fmu_track.fourier`).  A unit load at x = v t has
f = 2 pi delta(omega - xi v): at each omega it drives the single wavenumber xi_0 = omega / v,
which the supports scatter into xi_n = xi_0 - 2 pi n / d.  Solving the scalar Floquet
equation gives, with kappa = K / d, B' = sum_{n != 0} 1 / P(xi_n) and
S' = sum_{n != 0} e^{-i xi_n x} / P(xi_n),

    u(x, omega) = (1 / v) [e^{-i xi_0 x} (1 + kappa B') - kappa S'] / (P_0 + kappa + kappa P_0 B'),

a form that stays finite and well conditioned at omega = 0, where P_0 vanishes.  The fixed-
point history u(x, t) follows by inverse FFT; periodicity, u(x + d, t + d / v) = u(x, t),
gives the whole field from the histories at a few points of one bay.
"""
from dataclasses import dataclass

import numpy as np

from .fourier import time_from_spectrum
from .track import Track, floquet_waves

# Floquet harmonics kept on each side; the neglected terms fall off as n^-4 and the tail of
# B' is added in closed form.
HARMONICS = 32
# The time window is long enough when the response at its ends is below this fraction of
# the peak, or when doubling the lead and trail changes the history by less than it (ground
# that settles as 1/distance never quite returns to zero).
WINDOW_TOLERANCE = 1e-4
WINDOW_CHANGE = 1e-3
MAX_SAMPLES = 2**19


@dataclass(frozen=True)
class MovingLoadResult:
    """Rail deflection (m, downward) under a train at constant speed.

    `deflection[i, k]` is u(bay_positions[i], time[k]) with the front axle at x = v t
    (so it passes support 0 at t = 0); the axles trail it by `axle_offsets`.
    `sleeper[k]` is the displacement of the sleeper of support 0 at time[k] (every other
    support's is the same, a bay's travel later): what an instrument on the tie records.
    """

    speed: float
    spacing: float
    time: np.ndarray
    bay_positions: np.ndarray
    deflection: np.ndarray
    axle_offsets: np.ndarray
    wheel_loads: np.ndarray
    sleeper: np.ndarray

    def at(self, x: np.ndarray, t: np.ndarray) -> np.ndarray:
        """u(x, t) anywhere on the rail, by periodicity and linear interpolation."""
        x = np.asarray(x, float)
        t = np.asarray(t, float)
        d, v = self.spacing, self.speed
        bay = np.floor(x / d)
        sigma = x - bay * d
        tau = t - bay * d / v
        pos = np.append(self.bay_positions, d)
        # The point sigma = d is sigma = 0 one bay on: same history d / v later.
        field = np.vstack([self.deflection, self._shift(self.deflection[0], d / v)])
        i = np.clip(np.searchsorted(pos, sigma, side="right") - 1, 0, pos.size - 2)
        w = (sigma - pos[i]) / (pos[i + 1] - pos[i])
        lo = self._sample(field, i, tau)
        hi = self._sample(field, i + 1, tau)
        return (1 - w) * lo + w * hi

    def _shift(self, history: np.ndarray, delay: float) -> np.ndarray:
        return np.interp(self.time - delay, self.time, history, left=0.0, right=0.0)

    def _sample(self, field: np.ndarray, rows: np.ndarray, tau: np.ndarray) -> np.ndarray:
        t0, dt = self.time[0], self.time[1] - self.time[0]
        k = (tau - t0) / dt
        k0 = np.floor(k).astype(int)
        frac = k - k0
        n = self.time.size
        inside = (k0 >= 0) & (k0 < n - 1)
        k0c = np.clip(k0, 0, n - 2)
        val = (1 - frac) * field[rows, k0c] + frac * field[rows, k0c + 1]
        return np.where(inside, val, 0.0)

    def fixed_point(self, x: float) -> np.ndarray:
        """Deflection history (m) at a fixed rail point x over `time`."""
        return self.at(np.full_like(self.time, x), self.time)

    def under_axle(self, j: int) -> np.ndarray:
        """Deflection history (m) under axle j over `time`."""
        return self.at(self.speed * self.time - self.axle_offsets[j], self.time)

    def peak(self) -> dict:
        """Largest downward deflection: value (m), where in the bay, when, near which axle."""
        i, k = np.unravel_index(np.argmax(self.deflection), self.deflection.shape)
        value, t = _refined_peak(self.time, self.deflection[i], k)
        x = self.bay_positions[i]
        axles = self.speed * t - self.axle_offsets
        j = int(np.argmin(np.abs(axles - x)))
        return {
            "deflection": float(value),
            "position_in_bay": float(x),
            "time": float(t),
            "nearest_axle": j,
            "offset_from_axle": float(x - axles[j]),
        }

    def sleeper_peak(self) -> float:
        """Largest downward sleeper displacement (m)."""
        return _refined_peak(self.time, self.sleeper, int(np.argmax(self.sleeper)))[0]


def _refined_peak(time: np.ndarray, history: np.ndarray, k: int) -> tuple[float, float]:
    """The maximum of a sampled history near sample k and its time, by a parabola."""
    value, t = float(history[k]), float(time[k])
    if 0 < k < time.size - 1:
        ym, y0, yp = history[k - 1:k + 2]
        denom = ym - 2 * y0 + yp
        if denom < 0:
            step = 0.5 * (ym - yp) / denom
            value = float(y0 - 0.25 * (ym - yp) * step)
            t = t + step * (time[1] - time[0])
    return value, t


def unit_load_spectrum(track: Track, x: np.ndarray, omega: np.ndarray, speed: float) -> np.ndarray:
    """u(x, omega) (m s / N) for a unit constant load at x = v t on the periodic track,
    shape (len(x), len(omega))."""
    return unit_load_with_supports(track, x, omega, speed)[0]


def unit_load_with_supports(track: Track, x: np.ndarray, omega: np.ndarray, speed: float) -> tuple[np.ndarray, dict]:
    """unit_load_spectrum, and the support chain's responses per unit rail-seat
    displacement on the Bloch wave of each frequency (SupportChain.responses)."""
    rail, d = track.rail, track.spacing
    x = np.atleast_1d(np.asarray(x, float))
    omega = np.asarray(omega, float)
    ei, n_ax, m = rail.complex_bending_stiffness(omega), rail.axial_force, rail.mass_per_length
    xi0 = omega / speed
    harmonics = np.concatenate([np.arange(-HARMONICS, 0), np.arange(1, HARMONICS + 1)])
    xin = xi0[:, None] - 2 * np.pi * harmonics[None, :] / d
    inv_pn = 1 / (ei[:, None] * xin**4 - n_ax * xin**2 - m * omega[:, None] ** 2)
    p0 = ei * xi0**4 - n_ax * xi0**2 - m * omega**2
    # Tail of B' beyond the kept harmonics: sum_{|n|>H} (d / 2 pi n)^4 / EI ~ 2 (d/2pi)^4 / (3 EI H^3).
    tail = 2 * (d / (2 * np.pi)) ** 4 / (3 * ei * (HARMONICS + 0.5) ** 3)
    b_prime = inv_pn.sum(axis=1) + tail
    # The supports move as the Bloch wave of xi_0: coupled ground feels it.
    chain = track.support.responses(omega, xi0)
    kappa = chain["rail_seat_force"] / d
    # e^{-i xi_n x} = e^{-i xi_0 x} e^{+2 pi i n x / d}: the harmonic sum is one product.
    e0 = np.exp(-1j * np.outer(x, xi0))
    s_prime = e0 * (np.exp(2j * np.pi * np.outer(x, harmonics) / d) @ inv_pn.T)
    return (e0 * (1 + kappa * b_prime) - kappa * s_prime) / (p0 + kappa + kappa * p0 * b_prime) / speed, chain


def _decay_length(track: Track) -> float:
    """Distance (m) over which the static deflection bowl decays by e."""
    mu, _ = floquet_waves(track, np.array([0.0]))
    rate = -np.log(np.abs(mu[0]).max()) / track.spacing
    return 1.0 / max(rate, 1e-6)


def moving_loads(track: Track, axle_offsets, wheel_loads, speed: float, bay_points: int = 16) -> MovingLoadResult:
    """Rail deflection under constant wheel loads (N, downward) moving at `speed` (m/s).

    `axle_offsets` (m, >= 0) are the distances of the axles behind the front axle.  The
    track must be periodic: local defects need the time-domain model.
    """
    if not track.periodic:
        raise ValueError(
            "the moving-load solution needs a periodic track; this site overrides supports "
            f"{sorted(track.overrides)}"
        )
    if not speed > 0:
        raise ValueError(f"speed must be positive, got {speed!r} m/s")
    offsets = np.asarray(axle_offsets, float)
    loads = np.asarray(wheel_loads, float)
    d = track.spacing
    beta = (track.track_modulus() / (4 * track.rail.bending_stiffness)) ** 0.25
    ds = min(d / 16, 1 / (8 * beta))
    dt = ds / speed
    tail = np.ceil(6 * _decay_length(track) / ds) * ds
    positions = np.arange(bay_points) * d / bay_points
    previous = None
    while True:
        lead = tail
        span = lead + offsets.max() + tail
        n = int(2 ** np.ceil(np.log2(span / ds)))
        if n > MAX_SAMPLES:
            raise ValueError(
                f"the response at {speed:.1f} m/s does not decay within {MAX_SAMPLES} samples; "
                "the track is too lightly damped for a steady moving-load solution"
            )
        omega = 2 * np.pi * np.fft.fftfreq(n, dt)
        t0 = -lead / speed
        time = t0 + np.arange(n) * dt
        train = np.exp(-1j * omega[:, None] * offsets[None, :] / speed) @ loads
        shift = np.exp(1j * omega * t0)
        unit, chain = unit_load_with_supports(track, positions, omega, speed)
        spec = unit * (train * shift)[None, :]
        field = time_from_spectrum(spec, dt).real
        edge = max(1, n // 20)
        peak = np.abs(field).max()
        ends = max(np.abs(field[:, :edge]).max(), np.abs(field[:, -edge:]).max())
        if ends <= WINDOW_TOLERANCE * peak:
            break
        if previous is not None:
            old_time, old_field = previous
            k = int(round((old_time[0] - time[0]) / dt))
            common = min(old_time.size, n - k)
            change = np.abs(field[:, k:k + common] - old_field[:, :common]).max()
            if change <= WINDOW_CHANGE * peak:
                break
        previous = (time, field)
        tail *= 2
    # At frequency omega the supports move as the Bloch wave of omega / v, and each
    # sleeper follows its rail seat by the chain's ratio.
    sleeper = time_from_spectrum(spec[0] * chain["sleeper"], dt).real  # positions[0] = 0 is support 0
    return MovingLoadResult(speed, d, time, positions, field, offsets, loads, sleeper)
