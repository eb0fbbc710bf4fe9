"""Ground studies around a passing train on a 2.5D site: the surface wave field with its
wave-front arrival times (dissertation Fig. 4-17 to 4-19) and the vertical compressive
stress in the cross-section (Fig. 4-20, Table 4-5).  Speeds are m/s here.
"""
import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fmu_track.ground import GroundPassage, ground_passage, section_pool
from fmu_track.site import Site
from vehicle_models.train import Train

from .studies import ms_to_kmh, write_atomically

# The arrival-time front is fitted over this band of the ground beside the track (m from
# the centreline): beyond the embankment, short of the absorbing layers.
FRONT_BAND = (10.0, 30.0)
# Stresses below this share of a speed's peak are outside its zone of influence.
INFLUENCE = 0.1


@dataclass(frozen=True)
class GroundSummary:
    speed: float  # m/s
    peak_surface: float  # m, largest surface displacement beside the footprint
    arrival_y: np.ndarray  # m
    arrival: np.ndarray  # s, relative to the front axle
    front_slope: float  # s/m, d(arrival)/dy over FRONT_BAND
    cone: bool  # the front trails the train laterally (a Mach cone)
    cone_wave_speed: float | None  # m/s, the wave speed that cone implies
    cut_fraction: float


def summarise(passage: GroundPassage, footprint: float) -> GroundSummary:
    beside = passage.surface_y > footprint
    y = passage.surface_y[beside]
    tau = passage.arrival_times()[beside]
    band = (y >= FRONT_BAND[0]) & (y <= FRONT_BAND[1])
    if band.sum() < 2:  # a narrow section: all the ground beside the footprint
        band = np.ones_like(band)
    slope = float(np.polyfit(y[band], tau[band], 1)[0])
    # A front trailing at slope s comes from waves of speed c with s = sqrt(1/c^2 - 1/v^2).
    cone = slope > 0
    speed = float(1 / np.sqrt(slope**2 + 1 / passage.speed**2)) if cone else None
    return GroundSummary(passage.speed, float(np.abs(passage.surface[:, beside]).max()), y, tau, slope, cone,
                         speed, passage.cut_fraction)


def ground_dict(s: GroundSummary) -> dict:
    return {
        "speed_kmh": ms_to_kmh(s.speed),
        "peak_surface_displacement_mm": s.peak_surface * 1e3,
        "cone_shaped": s.cone,
        "cone_wave_speed_m_s": s.cone_wave_speed,
        "front_slope_s_per_m": s.front_slope,
        "forcing_above_band_percent": 100 * s.cut_fraction,
    }


def run_ground(site: Site, train: Train, speeds, out: Path, executor: str | None = "local") -> dict:
    """Surface field and arrival times at each speed (m/s), CSV and PNG under `out`."""
    out = Path(out)
    results = []
    pool = section_pool(site.support.subgrade, executor)
    try:
        passages = [ground_passage(site.track(v), train.axle_positions(), train.wheel_loads(), v, pool) for v in speeds]
    finally:
        pool.shutdown()
    for speed, passage in zip(speeds, passages):
        summary = summarise(passage, site.support.subgrade.footprint_length)
        kmh = f"{ms_to_kmh(speed):.0f}"
        files = {"field_csv": out / f"ground-{kmh}kmh.csv", "arrival_csv": out / f"arrival-{kmh}kmh.csv",
                 "plot": out / f"ground-{kmh}kmh.png"}
        _write_field_csv(passage, files["field_csv"])
        _write_arrival_csv(summary, files["arrival_csv"])
        _plot_ground(passage, summary, files["plot"], f"{site.name}, {train.name} at {kmh} km/h")
        results.append(ground_dict(summary) | {k: str(v) for k, v in files.items()})
    return {"site": site.name, "train": train.name, "speeds": results}


def run_stress(site: Site, train: Train, speeds, out: Path, executor: str | None = "local") -> dict:
    """Peak vertical compressive stress over the passage in the cross-section at each
    speed (m/s), CSV and one PNG with a panel per speed under `out`."""
    out = Path(out)
    pool = section_pool(site.support.subgrade, executor)
    try:
        passages = [ground_passage(site.track(v), train.axle_positions(), train.wheel_loads(), v, pool) for v in speeds]
    finally:
        pool.shutdown()
    peaks = [p.peak_stress() for p in passages]
    centres = passages[0].centres
    areas = _element_areas(site)
    rows = []
    for p, peak in zip(passages, peaks):
        inside = peak >= INFLUENCE * peak.max()
        under = np.abs(centres[:, 0]) <= site.support.subgrade.footprint_length
        rows.append({
            "speed_kmh": ms_to_kmh(p.speed),
            "peak_stress_kpa": float(peak.max()) / 1e3,
            "peak_stress_at_y_m": float(centres[np.argmax(peak), 0]),
            "peak_stress_at_z_m": float(centres[np.argmax(peak), 1]),
            # Both halves of the section: the model is the half about the centreline.
            "influence_area_m2": float(2 * areas[inside].sum()),
            "influence_depth_m": float(centres[inside & under, 1].max()),
            "forcing_above_band_percent": 100 * p.cut_fraction,
        })
    csv_path, png_path = out / "stress.csv", out / "stress.png"
    _write_stress_csv(centres, speeds, peaks, csv_path)
    _plot_stress(centres, speeds, peaks, png_path, f"{site.name}, {train.name}: peak vertical compressive stress",
                 (passages[0].surface_y, passages[0].surface_z))
    return {"site": site.name, "train": train.name, "influence_share": INFLUENCE, "speeds": rows,
            "csv": str(csv_path), "plot": str(png_path)}


def _element_areas(site: Site) -> np.ndarray:
    from fmu_track.fem25d.mesh import build_mesh

    sub = site.support.subgrade
    mesh = build_mesh(list(sub.layers), sub.footprint_length, sub.spec, sub.blocks)
    yz = mesh.nodes[mesh.elements]
    y, z = yz[..., 0], yz[..., 1]
    return 0.5 * np.abs((y * np.roll(z, -1, axis=1) - np.roll(y, -1, axis=1) * z).sum(axis=1))


def _write_rows(path: Path, header: list[str], rows) -> None:
    def write(tmp: Path):
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(header)
            w.writerows(rows)
    write_atomically(path, write)


def _write_field_csv(p: GroundPassage, path: Path) -> None:
    rows = ((f"{x:.3f}", f"{y:.3f}", f"{z:.3f}", f"{u * 1e3:.6g}")
            for i, x in enumerate(p.x) for y, z, u in zip(p.surface_y, p.surface_z, p.surface[i]))
    _write_rows(path, ["x_m", "y_m", "z_m", "vertical_displacement_mm"], rows)


def _write_arrival_csv(s: GroundSummary, path: Path) -> None:
    _write_rows(path, ["y_m", "arrival_s"], ((f"{y:.3f}", f"{t:.5f}") for y, t in zip(s.arrival_y, s.arrival)))


def _write_stress_csv(centres, speeds, peaks, path: Path) -> None:
    header = ["y_m", "z_m"] + [f"stress_{ms_to_kmh(v):.0f}kmh_kpa" for v in speeds]
    rows = ([f"{y:.3f}", f"{z:.3f}", *(f"{peak[e] / 1e3:.5g}" for peak in peaks)] for e, (y, z) in enumerate(centres))
    _write_rows(path, header, rows)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    write_atomically(path, lambda tmp: fig.savefig(tmp, dpi=120, format="png"))


def _plot_ground(p: GroundPassage, s: GroundSummary, path: Path, title: str) -> None:
    plt = _pyplot()
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 7.5))
    mesh = top.pcolormesh(p.x, p.surface_y, p.surface.T * 1e3, shading="auto", cmap="viridis")
    top.plot(-p.axle_offsets, np.zeros_like(p.axle_offsets), "w|", ms=8)
    fig.colorbar(mesh, ax=top, label="vertical displacement (mm, down)")
    top.set_ylim(0, min(40.0, p.surface_y.max()))
    top.set_xlabel("x along the track (m), train toward +x, front axle at 0")
    top.set_ylabel("y from centreline (m)")
    top.set_title(title)
    # Arrival times over the plan: the front reaches (x, y) at x / v + tau(y).
    x = np.linspace(-20, 20, 81)
    # Short of the absorbing layers, whose edge bends the last few metres of the front.
    keep = s.arrival_y <= min(40.0, 0.9 * p.surface_y.max())
    yy = s.arrival_y[keep]
    t = x[None, :] / p.speed + s.arrival[keep][:, None]
    lines = bottom.contour(x, yy, t, levels=12, colors="k", linewidths=0.8)
    bottom.clabel(lines, fmt="%.2f", fontsize=7)
    cone = f"cone, waves at {s.cone_wave_speed:.0f} m/s" if s.cone else "no cone"
    bottom.set_title(f"wave-front arrival times (s) after the front axle passes x = 0 ({cone})")
    bottom.set_xlabel("x (m)")
    bottom.set_ylabel("y (m)")
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def _plot_stress(centres, speeds, peaks, path: Path, title: str, surface) -> None:
    from matplotlib.tri import Triangulation

    plt = _pyplot()
    fig, axes = plt.subplots(1, len(speeds), figsize=(4 * len(speeds), 4.5), squeeze=False)
    near = (centres[:, 0] <= 15) & (centres[:, 1] <= 10)
    tri = Triangulation(centres[near, 0], centres[near, 1])
    # No contours across the air beside an embankment: drop triangles above the ground.
    mid = centres[near][tri.triangles].mean(axis=1)
    tri.set_mask(mid[:, 1] < np.interp(mid[:, 0], *surface))
    top = max(float(peak[near].max()) for peak in peaks) / 1e3
    for ax, v, peak in zip(axes[0], speeds, peaks):
        art = ax.tricontourf(tri, peak[near] / 1e3, levels=np.linspace(0, top, 15), cmap="magma_r", extend="max")
        ax.invert_yaxis()
        ax.set_title(f"{ms_to_kmh(v):.0f} km/h")
        ax.set_xlabel("y from centreline (m)")
        ax.set_ylabel("depth below the ballast (m)")
    fig.colorbar(art, ax=axes[0].tolist(), label="kPa")
    fig.suptitle(title)
    _save(fig, path)
    plt.close(fig)
