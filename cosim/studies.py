"""The studies users run, as library functions; the command line is a thin skin over them.

Speeds are m/s here; km/h exists only at the command line.
"""
import csv
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fmu_track.moving_load import moving_loads
from fmu_track.site import Site
from fmu_track.talbot import talbot_deflection
from fmu_track.track import receptance
from vehicle_models.train import Train

from .progress import progress



def kmh_to_ms(kmh: float) -> float:
    return kmh / 3.6


def ms_to_kmh(speed: float) -> float:
    return speed * 3.6


# Peak downward rail deflection measured at Kingston (Gao 2016, ch. 3): (site, train,
# speed km/h, field mm, dissertation model mm or None).
KINGSTON_FIELD = (
    ("kingston-site1", "acela", 193.0, 2.2, 2.3),
    ("kingston-site1", "acela", 222.0, 2.3, 2.4),
    ("kingston-site1", "acela", 240.0, 2.7, 2.8),
    ("kingston-site1", "regional", 110.0, 2.0, None),
    ("kingston-site2", "acela", 237.0, 2.1, None),
    ("kingston-site2", "regional", 150.0, 2.0, None),
)


def rail_position(site: Site, position: str | float) -> float:
    """'sleeper' (above a support), 'midspan', or metres along the track."""
    if position == "sleeper":
        return 0.0
    if position == "midspan":
        return site.spacing / 2
    return float(position)


def receptance_table(site: Site, position: float, freqs_hz) -> np.ndarray:
    """Complex point receptance (m/N) of the rail at `position` (m) for each frequency."""
    return receptance(site.track(), position, 2 * np.pi * np.asarray(freqs_hz, float))


@dataclass(frozen=True)
class Deflection:
    """Peak rail deflection under a train at one speed, with Talbot's value beside it and
    the sleeper's peak displacement (what the Kingston accelerometers, on the ties, saw)."""

    speed: float  # m/s
    peak_deflection: float  # m, downward
    position_in_bay: float  # m after the nearest support behind the peak
    nearest_axle: int
    offset_from_axle: float  # m, positive ahead of the axle
    talbot: float  # m
    peak_sleeper: float  # m, downward


def train_passage(site: Site, train: Train, speed: float):
    """The rail deflection field of the whole train passing at `speed` (m/s)."""
    return moving_loads(site.track(speed), train.axle_positions(), train.wheel_loads(), speed)


def peak_deflection(site: Site, train: Train, speed: float, passage=None) -> Deflection:
    """Peak deflection of a passage (computed here unless given) and Talbot's value."""
    passage = passage if passage is not None else train_passage(site, train, speed)
    peak = passage.peak()
    talbot = talbot_deflection(site.rail.bending_stiffness, site.track().track_modulus(),
                               train.axle_positions(), train.wheel_loads(), speed)
    return Deflection(speed, peak["deflection"], peak["position_in_bay"], peak["nearest_axle"],
                      peak["offset_from_axle"], talbot, passage.sleeper_peak())


@dataclass(frozen=True)
class KernelCheck:
    """A constant load moving over the track FMU's kernels against the frequency-domain
    moving-load solution: peak rail deflection under the load (m per N) and the largest
    difference over the steady passage, relative to the frequency-domain peak."""

    speed: float  # m/s
    time_domain: float
    frequency_domain: float
    largest_difference: float

    @property
    def peak_difference(self) -> float:
        return self.time_domain / self.frequency_domain - 1


def kernel_check(track, kernel, speed: float) -> KernelCheck:
    """One newton moving at `speed` (m/s) from x = 0 over the kernels for as many steps as
    their memory and two bays take: the time domain as the track FMU computes it."""
    from fmu_track.convolution import held_force_response

    if not (np.isfinite(speed) and speed > 0):
        raise ValueError(f"speed = {speed!r} m/s: must be > 0")
    steps = 2 * kernel.lags + int(np.ceil(2 * track.spacing / (speed * kernel.dt)))
    t, u = held_force_response(kernel, lambda t: np.array([speed * t]), [1.0], steps)
    steady = slice(kernel.lags, None)
    ref = moving_loads(track, [0.0], [1.0], speed).at(speed * t[steady], t[steady])
    peak = float(ref.max())
    return KernelCheck(speed, float(u[steady, 0].max()), peak, float(np.abs(u[steady, 0] - ref).max() / peak))


def write_history_csv(passage, path: Path) -> None:
    """Deflection histories (mm): of the rail at a sleeper and at midspan, of that sleeper,
    and of the rail under every axle."""
    d = passage.spacing
    columns = {"rail_at_sleeper_mm": passage.fixed_point(0.0), "rail_at_midspan_mm": passage.fixed_point(d / 2),
               "sleeper_mm": passage.sleeper}
    for j in range(passage.axle_offsets.size):
        columns[f"under_axle_{j}_mm"] = passage.under_axle(j)

    def write(tmp: Path):
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["time_s", *columns])
            for k, t in enumerate(passage.time):
                w.writerow([f"{t:.6f}", *(f"{col[k] * 1e3:.6g}" for col in columns.values())])
    write_atomically(path, write)


def speed_sweep(site: Site, train: Train, speeds, show_progress: bool = True) -> list[Deflection]:
    speeds = list(speeds)
    out = []
    for speed in progress(speeds, "speed sweep", enabled=show_progress):
        out.append(peak_deflection(site, train, speed))
    return out


def critical_speed(sweep: list[Deflection]) -> Deflection:
    """The sweep point with the largest peak deflection."""
    return max(sweep, key=lambda d: d.peak_deflection)


def write_atomically(path: Path, write) -> None:
    """Write through a temporary file in the same folder, so no half-written file is left."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_sweep_csv(sweep: list[Deflection], path: Path) -> None:
    def write(tmp: Path):
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["speed_kmh", "peak_deflection_mm", "talbot_mm", "position_in_bay_m", "nearest_axle",
                        "offset_from_axle_m", "peak_sleeper_mm"])
            for d in sweep:
                w.writerow([f"{ms_to_kmh(d.speed):.6g}", f"{d.peak_deflection * 1e3:.6g}", f"{d.talbot * 1e3:.6g}",
                            f"{d.position_in_bay:.4g}", d.nearest_axle, f"{d.offset_from_axle:.4g}",
                            f"{d.peak_sleeper * 1e3:.6g}"])
    write_atomically(path, write)


def plot_sweep(sweep: list[Deflection], path: Path, title: str, field=()) -> None:
    """Peak deflection versus speed, Talbot beside it, measured points if given
    as (speed m/s, deflection m) pairs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kmh = [ms_to_kmh(d.speed) for d in sweep]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.plot(kmh, [d.peak_deflection * 1e3 for d in sweep], "o-", label="this model")
    ax.plot(kmh, [d.talbot * 1e3 for d in sweep], "s--", label="Talbot (eq. 4-1, 4-2)")
    if field:
        ax.plot([ms_to_kmh(s) for s, _ in field], [u * 1e3 for _, u in field], "k^", ms=8, label="field (Gao 2016)")
    ax.set_xlabel("train speed (km/h)")
    ax.set_ylabel("peak downward rail deflection (mm)")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    write_atomically(path, lambda tmp: fig.savefig(tmp, dpi=120, format="png"))
    plt.close(fig)


def field_points(site: Site, train: Train) -> list[tuple[float, float]]:
    """Measured Kingston deflections for this site and train, (m/s, m)."""
    return [(kmh_to_ms(kmh), mm * 1e-3) for s, t, kmh, mm, _ in KINGSTON_FIELD if s == site.name and t == train.name]


def deflection_dict(d: Deflection) -> dict:
    """The JSON form of a Deflection: km/h and mm, as the command line reports them."""
    return {
        "speed_kmh": ms_to_kmh(d.speed),
        "peak_deflection_mm": d.peak_deflection * 1e3,
        "talbot_mm": d.talbot * 1e3,
        "position_in_bay_m": d.position_in_bay,
        "nearest_axle": d.nearest_axle,
        "offset_from_axle_m": d.offset_from_axle,
        "peak_sleeper_mm": d.peak_sleeper * 1e3,
    }


def write_soil_csv(freqs_hz, receivers, u: np.ndarray, x: float, path: Path) -> None:
    """Ground-surface receptance table: one row per frequency and receiver."""
    def write(tmp: Path):
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["frequency_hz", "y_m", "x_m", "real_m_per_n", "imag_m_per_n", "magnitude_m_per_n"])
            for f, row in zip(freqs_hz, u):
                for y, v in zip(receivers, row):
                    w.writerow([f"{f:g}", f"{y:g}", f"{x:g}", f"{v.real:.6e}", f"{v.imag:.6e}", f"{abs(v):.6e}"])
    write_atomically(path, write)


def plot_soil(freqs_hz, receivers, u: np.ndarray, path: Path, title: str) -> None:
    """Magnitude of the ground-surface receptance against distance, one line a frequency."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for f, row in zip(freqs_hz, u):
        ax.semilogy(receivers, np.abs(row), "o-", label=f"{f:g} Hz")
    ax.set_xlabel("distance from the track centreline (m)")
    ax.set_ylabel("|vertical surface receptance| (m/N)")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    write_atomically(path, lambda tmp: fig.savefig(tmp, dpi=120, format="png"))
    plt.close(fig)
