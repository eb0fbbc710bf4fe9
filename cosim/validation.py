"""The Kingston validation table of docs/validation.md: field, dissertation model and ours,
and the grid over pad and ballast stiffness the shared pad and ballast were chosen on.

Ours twice: the rail's peak deflection, as the issue and the dissertation name the
measurement, and the sleeper's, which is what was measured: the accelerometers sat on steel
plates epoxied to the concrete ties (Gao 2016, ch. 3, Fig. 3-7 and 3-22, "vertical
displacement of tie").  The two differ by the pad's compression.

Run: python -m cosim.validation [SITE1 SITE2]          the table (default: the 2.5D sites)
     python -m cosim.validation --grid [SITE1 SITE2]   mean and largest error per pad and
                                                       ballast on the published ranges
"""
import sys
from dataclasses import replace

import numpy as np

from fmu_track.site import load_site
from vehicle_models.train import load_train

from .studies import KINGSTON_FIELD, kmh_to_ms, peak_deflection


# Published ranges per rail seat (N/m), as the site files cite them: studded rubber pads
# 100-350 MN/m (Thompson 2009; Knothe and Grassie 1993), ballast 50-200 MN/m (Zhai, Wang and
# Lin 2004; Thompson 2009), five points each.
PADS = np.linspace(100e6, 350e6, 5)
BALLASTS = np.linspace(50e6, 200e6, 5)


def kingston_rows(site1: str, site2: str, pad: float | None = None, ballast: float | None = None) -> list[dict]:
    """One row per Kingston measurement, computed on the named sites, with the pad and
    ballast stiffness (N/m) replaced when given (both sites alike)."""
    sites = {"kingston-site1": load_site(site1), "kingston-site2": load_site(site2)}
    for key, site in sites.items():
        support = site.support
        if pad is not None:
            support = replace(support, pad_stiffness=pad)
        if ballast is not None:
            support = replace(support, ballast_stiffness=ballast)
        sites[key] = replace(site, support=support)
    rows = []
    for site, train, kmh, field_mm, model_mm in KINGSTON_FIELD:
        d = peak_deflection(sites[site], load_train(train), kmh_to_ms(kmh))
        rows.append({"site": site, "train": train, "speed_kmh": kmh, "field_mm": field_mm,
                     "dissertation_mm": model_mm, "ours_mm": d.peak_deflection * 1e3,
                     "tie_mm": d.peak_sleeper * 1e3})
    return rows


def markdown(rows: list[dict]) -> str:
    lines = ["| site | train | speed (km/h) | dissertation model | field | ours, rail | vs field | ours, tie | vs field |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        model = "-" if r["dissertation_mm"] is None else f"{r['dissertation_mm']:.1f}"
        lines.append(f"| {r['site'][-1]} | {r['train']} | {r['speed_kmh']:g} | {model} | {r['field_mm']:.1f} | "
                     f"{r['ours_mm']:.2f} | {100 * (r['ours_mm'] / r['field_mm'] - 1):+.1f}% | "
                     f"{r['tie_mm']:.2f} | {100 * (r['tie_mm'] / r['field_mm'] - 1):+.1f}% |")
    for key, what in (("ours_mm", "rail"), ("tie_mm", "tie")):
        e = np.abs(errors(rows, key))
        lines.append(f"\n{what}: mean absolute error {100 * e.mean():.1f}%, largest {100 * e.max():.1f}%")
    return "\n".join(lines)


def errors(rows: list[dict], key: str = "ours_mm") -> np.ndarray:
    """Relative differences from the field of the rail's peaks ("ours_mm") or the ties' ("tie_mm")."""
    return np.array([r[key] / r["field_mm"] - 1 for r in rows])


def pad_ballast_grid(site1: str, site2: str, pads=PADS, ballasts=BALLASTS) -> list[dict]:
    """Mean and largest absolute error of the six rows at every pad and ballast, of the
    rail's peaks and of the ties'."""
    out = []
    for pad in pads:
        for ballast in ballasts:
            rows = kingston_rows(site1, site2, pad, ballast)
            rail, tie = np.abs(errors(rows)), np.abs(errors(rows, "tie_mm"))
            out.append({"pad_mn_per_m": pad / 1e6, "ballast_mn_per_m": ballast / 1e6,
                        "mean_error_percent": 100 * rail.mean(), "largest_error_percent": 100 * rail.max(),
                        "tie_mean_error_percent": 100 * tie.mean(), "tie_largest_error_percent": 100 * tie.max()})
    return out


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if a != "--grid"]
    names = args[:2] if len(args) >= 2 else ["kingston-site1-fem25d", "kingston-site2-fem25d"]
    if "--grid" in sys.argv:
        print("| pad (MN/m) | ballast (MN/m) | rail: mean error | largest | tie: mean error | largest |\n"
              "|---|---|---|---|---|---|")
        for g in pad_ballast_grid(*names):
            print(f"| {g['pad_mn_per_m']:g} | {g['ballast_mn_per_m']:g} | {g['mean_error_percent']:.1f}% | "
                  f"{g['largest_error_percent']:.1f}% | {g['tie_mean_error_percent']:.1f}% | "
                  f"{g['tie_largest_error_percent']:.1f}% |")
    else:
        print(markdown(kingston_rows(*names)))
