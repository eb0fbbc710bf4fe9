"""`trackfmu`: the command line.  It parses arguments, converts km/h to m/s and calls the
library; every command prints one JSON object with --json, and bad input exits with
status 2 and one line naming the problem."""
import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from fmu_track.site import SiteError, load_site
from vehicle_models.train import TrainError, load_train

from . import studies
from .progress import progress
from .studies import kmh_to_ms, ms_to_kmh


class InputError(ValueError):
    """Bad command-line input."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise InputError(message)


def _numbers(text: str, what: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise InputError(f"{what} '{text}': expected numbers separated by commas") from None
    if not values or not all(np.isfinite(values)):
        raise InputError(f"{what} '{text}': expected finite numbers separated by commas")
    return values


def _speed(text: str) -> float:
    values = _numbers(text, "--speed")
    if len(values) != 1 or values[0] <= 0:
        raise InputError(f"--speed '{text}': expected one speed > 0 in km/h")
    return values[0]


def _speed_range(text: str) -> list[float]:
    parts = text.split(":")
    try:
        start, stop, step = (float(p) for p in parts)
    except ValueError:
        raise InputError(f"--speeds '{text}': expected START:STOP:STEP in km/h, for example 100:320:10") from None
    if not (0 < start <= stop and step > 0) or not all(np.isfinite([start, stop, step])):
        raise InputError(f"--speeds '{text}': need 0 < START <= STOP and STEP > 0 (km/h)")
    count = int(np.floor((stop - start) / step + 1e-9)) + 1
    if count > 500:
        raise InputError(f"--speeds '{text}': {count} speeds; at most 500")
    return [start + i * step for i in range(count)]


def _position(site, text: str) -> float:
    if text in ("sleeper", "midspan"):
        return studies.rail_position(site, text)
    try:
        x = float(text)
    except ValueError:
        raise InputError(f"--position '{text}': expected sleeper, midspan or a distance in metres") from None
    if not np.isfinite(x):
        raise InputError(f"--position '{text}': expected a finite distance in metres")
    return x


def _emit(args, payload: dict, text: str) -> None:
    print(json.dumps(payload) if args.json else text)


def cmd_receptance(args) -> None:
    site = load_site(args.site)
    x = _position(site, args.position)
    freqs = _numbers(args.freqs, "--freqs")
    if min(freqs) < 0:
        raise InputError(f"--freqs '{args.freqs}': frequencies must be >= 0 Hz")
    r = studies.receptance_table(site, x, freqs)
    payload = {
        "site": site.name, "position_m": x, "frequencies_hz": freqs,
        "receptance_real_m_per_n": r.real.tolist(), "receptance_imag_m_per_n": r.imag.tolist(),
        "magnitude_m_per_n": np.abs(r).tolist(), "phase_deg": np.degrees(np.angle(r)).tolist(),
    }
    lines = [f"rail receptance at x = {x:g} m on {site.name} (m/N, downward)",
             f"{'f (Hz)':>10} {'real':>13} {'imag':>13} {'|G|':>12} {'phase (deg)':>12}"]
    lines += [f"{f:10.2f} {v.real:13.5e} {v.imag:13.5e} {abs(v):12.5e} {np.degrees(np.angle(v)):12.2f}" for f, v in zip(freqs, r)]
    _emit(args, payload, "\n".join(lines))


def cmd_deflection(args) -> None:
    site, train = load_site(args.site), load_train(args.train)
    kmh = _speed(args.speed)
    passage = studies.train_passage(site, train, kmh_to_ms(kmh))
    d = studies.peak_deflection(site, train, kmh_to_ms(kmh), passage)
    payload = {"site": site.name, "train": train.name, **studies.deflection_dict(d)}
    if args.history:
        studies.write_history_csv(passage, Path(args.history))
        payload["history"] = args.history
    text = (f"{train.name} at {kmh:g} km/h on {site.name}: peak downward rail deflection "
            f"{d.peak_deflection * 1e3:.3f} mm ({d.offset_from_axle:+.2f} m from axle {d.nearest_axle}, "
            f"{d.position_in_bay:.3f} m after a support); sleeper {d.peak_sleeper * 1e3:.3f} mm; "
            f"Talbot {d.talbot * 1e3:.3f} mm"
            + (f"; histories in {args.history}" if args.history else ""))
    _emit(args, payload, text)


def _sweep(site, train, speeds_kmh, csv_path, png_path) -> dict:
    start = time.perf_counter()
    # The progress bar goes to stderr, so --json output on stdout stays one object.
    sweep = studies.speed_sweep(site, train, [kmh_to_ms(v) for v in speeds_kmh])
    studies.write_sweep_csv(sweep, csv_path)
    studies.plot_sweep(sweep, png_path, f"{train.name} on {site.name}", studies.field_points(site, train))
    top = studies.critical_speed(sweep)
    return {
        "site": site.name, "train": train.name,
        "speeds_kmh": [ms_to_kmh(d.speed) for d in sweep],
        "peak_deflection_mm": [d.peak_deflection * 1e3 for d in sweep],
        "talbot_mm": [d.talbot * 1e3 for d in sweep],
        "max_deflection_mm": top.peak_deflection * 1e3, "max_at_speed_kmh": ms_to_kmh(top.speed),
        "csv": str(csv_path), "plot": str(png_path), "wall_s": time.perf_counter() - start,
    }


def _sweep_text(p: dict) -> str:
    rows = [f"{'km/h':>8} {'peak (mm)':>10} {'Talbot (mm)':>12}"]
    rows += [f"{v:8.1f} {u:10.3f} {t:12.3f}" for v, u, t in zip(p["speeds_kmh"], p["peak_deflection_mm"], p["talbot_mm"])]
    rows.append(f"largest: {p['max_deflection_mm']:.3f} mm at {p['max_at_speed_kmh']:g} km/h; "
                f"wrote {p['csv']} and {p['plot']} in {p['wall_s']:.1f} s")
    return "\n".join(rows)


def cmd_sweep(args) -> None:
    site, train = load_site(args.site), load_train(args.train)
    payload = _sweep(site, train, _speed_range(args.speeds), Path(args.out), Path(args.plot))
    _emit(args, payload, _sweep_text(payload))


def _sensors(args):
    from fmu_track.fmu_interface import Sensors

    points = _numbers(args.rail_points, "--rail-points") if args.rail_points else []
    sleepers = _numbers(args.sleepers, "--sleepers") if args.sleepers else []
    if any(m != int(m) for m in sleepers):
        raise InputError(f"--sleepers '{args.sleepers}': expected whole support numbers (0 is the support at x = 0)")
    return Sensors(tuple(points), tuple(int(m) for m in sleepers))


def cmd_build_track(args) -> None:
    from fmu_track.defects import baseline, defect_supports

    from .fmu_build import build_track_fmu
    from .studies import kmh_to_ms

    site = load_site(args.site)
    wheels = int(args.wheels) if args.wheels.isdigit() else None
    if wheels is None or not 1 <= wheels <= 256:
        raise InputError(f"--wheels '{args.wheels}': expected a whole number of wheels from 1 to 256")
    step = _numbers(args.step, "--step")[0]
    if step <= 0:
        raise InputError(f"--step '{args.step}': expected a communication step > 0 s")
    reach = None if args.reach is None else _numbers(args.reach, "--reach")[0]
    if reach is not None and reach <= 0:
        raise InputError(f"--reach '{args.reach}': expected a distance > 0 m")
    top_kmh = _numbers(args.top_speed, "--top-speed")[0]
    if top_kmh <= 0:
        raise InputError(f"--top-speed '{args.top_speed}': expected a speed > 0 km/h")
    checks = _numbers(args.check, "--check") if args.check else []
    if any(v <= 0 for v in checks):
        raise InputError(f"--check '{args.check}': speeds must be > 0 km/h")
    if not args.json:
        print(f"building the track FMU of {site.name}: {wheels} wheels, kernels for a {step:g} s step ...", flush=True)
    b = build_track_fmu(site, wheels, Path(args.out), step, _sensors(args), reach=reach,
                        top_speed=kmh_to_ms(top_kmh))
    k = b.kernel
    payload = {"fmu": str(b.path), "model_identifier": b.model_identifier, "site": site.name, "wheels": wheels,
               "step_s": step, "kernel_memory_s": k.memory, "kernel_lags": k.lags,
               "kernel_reach_m": [float(k.offsets[0]), float(k.offsets[-1])], "tail_energy_fraction": k.tail_fraction,
               "instantaneous_compliance_m_per_n": k.instantaneous_compliance, "kernel_s": round(b.seconds_kernel, 2),
               "top_speed_kmh": top_kmh}
    lines = [f"{b.path}: track FMU {b.model_identifier}, kernel memory {k.memory:.3f} s "
             f"({k.lags} steps), reach {k.offsets[0]:.1f} to {k.offsets[-1]:.1f} m, energy beyond the cuts "
             f"{k.tail_fraction:.1e}, kernels ready in {b.seconds_kernel:.1f} s, multirate sum set up for wheels "
             f"up to {top_kmh:g} km/h"]
    defects = defect_supports(site.track()).tolist()
    payload["defect_supports"] = defects
    if defects:
        lines.append(f"  overridden supports {defects} enter as fixed sources on the kernels of the periodic track"
                     + (" (which --check checks)" if checks else ""))
    if checks:
        from .studies import kernel_check

        payload["kernel_check"] = []
        track = baseline(site.track())
        for kmh in checks:
            c = kernel_check(track, k, kmh_to_ms(kmh))
            payload["kernel_check"].append({
                "speed_kmh": kmh, "time_domain_mm_per_100kn": round(1e8 * c.time_domain, 4),
                "frequency_domain_mm_per_100kn": round(1e8 * c.frequency_domain, 4),
                "peak_difference_percent": round(100 * c.peak_difference, 2),
                "largest_difference_percent": round(100 * c.largest_difference, 2)})
            lines.append(f"  a load moving at {kmh:g} km/h: {1e8 * c.time_domain:.3f} mm per 100 kN over the kernels, "
                         f"{1e8 * c.frequency_domain:.3f} mm in the frequency domain ({100 * c.peak_difference:+.2f} %), "
                         f"largest difference {100 * c.largest_difference:.2f} % of the peak")
    _emit(args, payload, "\n".join(lines))


def _irregularity(text):
    from vehicle_models.irregularity import load_profile, synthesize

    if not text or text == "none":
        return None
    if text.startswith("fra:"):
        parts = text.split(":")
        if len(parts) != 3 or not parts[1].isdigit() or not parts[2].isdigit():
            raise InputError(f"--irregularity '{text}': expected fra:CLASS:SEED, for example fra:6:1")
        return synthesize(int(parts[1]), 2000.0, 0.05, int(parts[2]))
    return load_profile(Path(text))


def cmd_build_vehicle(args) -> None:
    from vehicle_models.vehicle import load_vehicle

    from .fmu_build import build_vehicle_fmu

    vehicle = load_vehicle(args.vehicle)
    irregularity = _irregularity(args.irregularity)
    path = build_vehicle_fmu(vehicle, Path(args.out), irregularity)
    payload = {"fmu": str(path), "vehicle": vehicle.name,
               "irregularity": irregularity.source if irregularity is not None else "none"}
    _emit(args, payload, f"{path}: vehicle FMU of the {vehicle.name}, rail irregularity {payload['irregularity']}")


def _run_scenario(path: Path, show_progress: bool) -> dict:
    from .master import run
    from .results import write_all
    from .scenario import load_scenario

    scenario = load_scenario(path)
    result = run(scenario, show_progress)
    return write_all(result, scenario.output)


def _run_text(summary: dict) -> str:
    warnings = "".join(f"\nwarning from FMU {w}" for w in summary.get("fmu_warnings", []))
    return (f"{summary['scenario']}: {summary['steps']} steps of {summary['step_s']:g} s ({summary['algorithm']}), "
            f"peak contact force {summary['peak_contact_force_kn']:.1f} kN, peak rail deflection "
            f"{summary['peak_rail_deflection_mm']:.3f} mm, wall {summary['wall_s']:.1f} s "
            f"({summary['real_time_factor']:.2f} x real time)\nresults: {summary['results_csv']}, plots: "
            + ", ".join(summary["plots"]) + warnings)


def cmd_run(args) -> None:
    summary = _run_scenario(Path(args.scenario), not args.json)
    _emit(args, summary, _run_text(summary))


def cmd_demo(args) -> None:
    from vehicle_models.irregularity import synthesize
    from vehicle_models.vehicle import load_vehicle

    from .coupling import vehicle_on_track, write_scenario
    from .fmu_build import build_track_fmu, build_vehicle_fmu

    out = Path(args.out)
    speed_kmh = 193.0
    say = (lambda text: None) if args.json else (lambda text: print(text, flush=True))
    say(f"trackfmu demo: the Acela power car at {speed_kmh:g} km/h on Kingston site 1, co-simulated: the 10-DOF "
        "vehicle FMU with Hertz contact and an FRA class 6 rail, coupled by fmpy to the track FMU")
    site, vehicle = load_site("kingston-site1"), load_vehicle("acela-power-car")
    say("1/3 building the track FMU (impulse-response kernels; cached under build/cache after the first run)")
    track = build_track_fmu(site, 4, out / "track.fmu")
    say(f"    {track.path}: kernel memory {track.kernel.memory:.3f} s, ready in {track.seconds_kernel:.1f} s")
    say("2/3 building the vehicle FMU")
    vehicle_fmu = build_vehicle_fmu(vehicle, out / "vehicle.fmu", synthesize(6, 2000.0, 0.05, 1))
    say(f"    {vehicle_fmu}")
    say("3/3 co-simulating 2 s at a 1e-4 s step")
    text = vehicle_on_track("demo", track.path, vehicle_fmu, out, kmh_to_ms(speed_kmh), 20.0, 2.0)
    scenario = write_scenario(out / "demo.toml", text)
    summary = _run_scenario(scenario, not args.json)
    summary["scenario_file"] = str(scenario)
    _emit(args, summary, _run_text(summary) + f"\nscenario: {scenario} (edit it and rerun with trackfmu run)")


def _fem25d_site(name: str, why: str):
    """The site, if its subgrade is the 2.5D section; `why` ends the message otherwise."""
    from fmu_track.fem25d.subgrade import Fem25dSubgrade

    site = load_site(name)
    if not isinstance(site.support.subgrade, Fem25dSubgrade):
        raise InputError(f"{name}: subgrade type is not fem25d; {why}")
    return site


def cmd_greens(args) -> None:
    from fmu_track.fem25d.subgrade import load_or_build

    site = _fem25d_site(args.site, "there is no 2.5D table to build")
    sub = site.support.subgrade
    start = time.perf_counter()
    table = load_or_build(sub, args.executor)
    wall = time.perf_counter() - start
    payload = {
        "site": site.name, "cache_key": sub.key(), "wavenumbers": int(table.xi.size),
        "xi_min_rad_per_m": float(table.xi[0]), "xi_max_rad_per_m": float(table.xi[-1]),
        "max_frequency_hz": table.omega_max / (2 * np.pi), "reduced_orders": [s.order for s in table.sweeps],
        "level": sub.level, "wall_s": wall,
    }
    _emit(args, payload, f"{site.name}: 2.5D compliance table, {table.xi.size} wavenumbers "
          f"{table.xi[0]:g}-{table.xi[-1]:g} rad/m, 0-{payload['max_frequency_hz']:g} Hz, reduced orders "
          f"{min(payload['reduced_orders'])}-{max(payload['reduced_orders'])}, ready in {wall:.1f} s (key {sub.key()})")


def cmd_soil(args) -> None:
    from fmu_track.fem25d.surface import surface_receptance

    site = _fem25d_site(args.site, "the ground surface is not modelled")
    sub = site.support.subgrade
    freqs = _numbers(args.freqs, "--freqs")
    receivers = _numbers(args.receivers, "--receivers")
    if min(freqs) <= 0:
        raise InputError(f"--freqs '{args.freqs}': frequencies must be > 0 Hz")
    x = _numbers(args.x, "--x")[0]
    u = surface_receptance(sub, freqs, receivers, x, progress=lambda it: progress(it, "frequencies"), executor=args.executor)
    payload = {"site": site.name, "x_m": x, "frequencies_hz": freqs, "receivers_m": receivers,
               "displacement_real_m_per_n": u.real.tolist(), "displacement_imag_m_per_n": u.imag.tolist(),
               "magnitude_m_per_n": np.abs(u).tolist()}
    if args.out:
        studies.write_soil_csv(freqs, receivers, u, x, Path(args.out))
        payload["csv"] = args.out
    if args.plot:
        studies.plot_soil(freqs, receivers, u, Path(args.plot), f"ground-surface receptance, {site.name}, x = {x:g} m")
        payload["plot"] = args.plot
    lines = [f"ground-surface vertical receptance on {site.name} at x = {x:g} m (m/N per unit force under each rail)",
             f"{'f (Hz)':>8} " + " ".join(f"{'y=' + format(r, 'g') + ' m':>24}" for r in receivers)]
    lines += [f"{f:8.2f} " + " ".join(f"{v.real:11.3e}{v.imag:+11.3e}j " for v in row) for f, row in zip(freqs, u)]
    _emit(args, payload, "\n".join(lines))


def _speed_list(text: str, option: str) -> list[float]:
    speeds = _numbers(text, option)
    if min(speeds) <= 0:
        raise InputError(f"{option} '{text}': speeds must be > 0 km/h")
    return [kmh_to_ms(v) for v in speeds]


def cmd_ground(args) -> None:
    from .ground_studies import run_ground

    site = _fem25d_site(args.site, "the ground field needs the 2.5D cross-section")
    train = load_train(args.train)
    payload = run_ground(site, train, _speed_list(args.speed, "--speed"), Path(args.out), args.executor)
    lines = [f"ground surface around the {train.name} on {site.name} (files under {args.out}):"]
    for r in payload["speeds"]:
        cone = f"cone-shaped, waves at {r['cone_wave_speed_m_s']:.0f} m/s" if r["cone_shaped"] else "no cone"
        lines.append(f"  {r['speed_kmh']:.0f} km/h: peak surface displacement {r['peak_surface_displacement_mm']:.2f} mm "
                     f"beside the track, front {cone}; {r['plot']}")
    _emit(args, payload, "\n".join(lines))


def cmd_stress(args) -> None:
    from .ground_studies import run_stress

    site = _fem25d_site(args.site, "the subgrade stress needs the 2.5D cross-section")
    train = load_train(args.train)
    payload = run_stress(site, train, _speed_list(args.speeds, "--speeds"), Path(args.out), args.executor)
    lines = [f"peak vertical compressive stress in the subgrade of {site.name} under the {train.name} "
             f"(zone of influence: at least {100 * payload['influence_share']:.0f} % of the peak)"]
    for r in payload["speeds"]:
        lines.append(f"  {r['speed_kmh']:.0f} km/h: {r['peak_stress_kpa']:.1f} kPa at depth {r['peak_stress_at_z_m']:.2f} m, "
                     f"zone {r['influence_area_m2']:.1f} m2 reaching {r['influence_depth_m']:.1f} m")
    lines.append(f"files: {payload['csv']}, {payload['plot']}")
    _emit(args, payload, "\n".join(lines))


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="trackfmu", description="Coupled vehicle-track-soil dynamics: track studies and FMUs.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    r = sub.add_parser("receptance", help="complex rail receptance (m/N) at given frequencies")
    r.add_argument("site", help="packaged site name or path to a site TOML file")
    r.add_argument("--position", default="sleeper", help="sleeper, midspan or metres along the track")
    r.add_argument("--freqs", required=True, help="frequencies in Hz, comma separated")
    r.set_defaults(run=cmd_receptance)

    d = sub.add_parser("deflection", help="peak rail deflection under a train at one speed")
    d.add_argument("site")
    d.add_argument("--train", required=True, help="packaged train name or path to a train TOML file")
    d.add_argument("--speed", required=True, help="train speed in km/h")
    d.add_argument("--history", help="CSV file for the deflection histories at a sleeper, at midspan and under each axle")
    d.set_defaults(run=cmd_deflection)

    s = sub.add_parser("sweep", help="peak rail deflection versus speed, Talbot beside it")
    s.add_argument("site")
    s.add_argument("--train", required=True)
    s.add_argument("--speeds", required=True, help="START:STOP:STEP in km/h")
    s.add_argument("--out", required=True, help="CSV file to write")
    s.add_argument("--plot", required=True, help="PNG file to write")
    s.set_defaults(run=cmd_sweep)

    g = sub.add_parser("greens", help="build and cache the 2.5D subgrade compliance table of a site")
    g.add_argument("site")
    g.add_argument("--executor", default="local",
                   help="local (processes on this machine, default) or the address of a Dask scheduler, e.g. tcp://10.0.0.5:8786")
    g.set_defaults(run=cmd_greens)

    so = sub.add_parser("soil", help="ground-surface vertical receptance at receivers for a harmonic load at the track")
    so.add_argument("site")
    so.add_argument("--freqs", required=True, help="frequencies in Hz, comma separated")
    so.add_argument("--receivers", required=True, help="lateral distances from the track centreline in m, beside the loaded footprint, comma separated")
    so.add_argument("--x", default="0", help="distance along the track from the load, m (default 0)")
    so.add_argument("--out", help="CSV file to write")
    so.add_argument("--plot", help="PNG file to write")
    so.add_argument("--executor", default="local", help="local (default) or the address of a Dask scheduler")
    so.set_defaults(run=cmd_soil)

    gr = sub.add_parser("ground", help="ground-surface field and wave-front arrival times around a passing train (2.5D sites)")
    gr.add_argument("site")
    gr.add_argument("--train", required=True)
    gr.add_argument("--speed", required=True, help="train speeds in km/h, comma separated")
    gr.add_argument("--out", default="build/ground", help="folder for CSV and PNG files (default build/ground)")

    st = sub.add_parser("stress", help="peak vertical compressive stress in the cross-section under a passing train (2.5D sites)")
    st.add_argument("site")
    st.add_argument("--train", required=True)
    st.add_argument("--speeds", required=True, help="train speeds in km/h, comma separated, e.g. 18,125,240,306")
    st.add_argument("--out", default="build/stress", help="folder for CSV and PNG files (default build/stress)")
    for cmd, run in ((gr, cmd_ground), (st, cmd_stress)):
        cmd.add_argument("--executor", default="local", help="local (default) or the address of a Dask scheduler")
        cmd.set_defaults(run=run)

    bt = sub.add_parser("build-track", help="build the track FMU of a site (FMI 2.0 Co-Simulation)")
    bt.add_argument("site")
    bt.add_argument("--wheels", required=True, help="number of wheels on the modelled rail")
    bt.add_argument("--out", required=True, help="FMU file to write")
    bt.add_argument("--step", default="1e-4", help="communication step in s the kernels are built for (default 1e-4)")
    bt.add_argument("--reach", help="m each side of a wheel the kernels reach (default 20, 30 where the ground "
                    "couples the supports; soft ground near its critical speed needs more, docs/site-format.md)")
    bt.add_argument("--check", help="speeds in km/h, comma separated: a load moving at each over the kernels against "
                    "the frequency-domain moving-load solution")
    bt.add_argument("--top-speed", default="360", help="km/h: the fastest wheel the multirate sum keeps its error "
                    "bound for (default 360; lower lets soft ground's kernels sum faster, a faster wheel is warned "
                    "of)")
    bt.add_argument("--rail-points", help="rail deflection sensors, m along the track, comma separated")
    bt.add_argument("--sleepers", help="sleeper sensors (displacement, acceleration, subgrade force), support numbers")
    bt.set_defaults(run=cmd_build_track)

    bv = sub.add_parser("build-vehicle", help="build the 10-DOF vehicle FMU (FMI 2.0 Co-Simulation)")
    bv.add_argument("vehicle", help="packaged vehicle name or path to a vehicle TOML file")
    bv.add_argument("--out", required=True, help="FMU file to write")
    bv.add_argument("--irregularity", default="none", help="none, fra:CLASS:SEED (FRA track class 1-6) or a CSV profile x_m,r_m")
    bv.set_defaults(run=cmd_build_vehicle)

    ru = sub.add_parser("run", help="run a co-simulation scenario (docs/scenario-format.md)")
    ru.add_argument("scenario", help="scenario TOML file")
    ru.set_defaults(run=cmd_run)

    m = sub.add_parser("demo", help="the main job: the Acela power car co-simulated on Kingston site 1 at 193 km/h")
    m.add_argument("--out", default="build/demo", help="folder for FMUs and results (default build/demo)")
    m.set_defaults(run=cmd_demo)

    for cmd in (r, d, s, g, so, gr, st, bt, bv, ru, m):
        cmd.add_argument("--json", action="store_true", help="print exactly one JSON object on stdout")
    return p


def main(argv=None) -> int:
    try:
        args = build_parser().parse_args(argv)
        args.run(args)
    except (InputError, SiteError, TrainError, ValueError, OSError, RuntimeError) as exc:
        print(f"trackfmu: error: {exc}".splitlines()[0], file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
