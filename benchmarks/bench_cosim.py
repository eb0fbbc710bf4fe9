"""Co-simulation speed: the two Python FMUs under the fmpy master, and where the time goes.

    python benchmarks/bench_cosim.py [--runs 5] [--acela-duration 0.05] [--skip-coupled] [--items 1,6]

1. One 10-DOF vehicle (4 wheels) on Kingston site 1 at 193 km/h, 1e-4 s step, 2 s:
   wall time and real-time factor (wall over simulated time).
2. The whole Acela set (2 power cars, 6 coaches: 32 wheels) on one track FMU, eight
   vehicle FMUs, for a shorter time: wall time per step and real-time factor.
3. A profile of run 1 (the top functions by own time).
4. Run 1 on the soft ground of kingston-site1-fem25d (2.5D section, at the local level), for
   --soil-duration s; its kernels are built once (about 200 s) and then read from
   build/cache.
5. The same at the coupled level, the site's default, for --coupled-duration s; its kernels
   take tens of minutes to build the first time (--skip-coupled leaves it out).
6. Run 1 over three hanging ties (supports 100 to 102, ballast gone), which the track FMU
   carries as fixed sources on the periodic kernels.
`--items` picks some of 1, 2, 4, 5, 6 (3 comes with 1).
Figures go to docs/benchmarks.md by hand, with the machine and the date.
"""
import argparse
import cProfile
import dataclasses
import io
import pstats
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from cosim.coupling import vehicle_on_track, write_scenario  # noqa: E402
from cosim.fmu_build import build_track_fmu, build_vehicle_fmu  # noqa: E402
from cosim.master import run  # noqa: E402
from cosim.scenario import load_scenario  # noqa: E402
from cosim.studies import kmh_to_ms  # noqa: E402
from fmu_track.site import load_site  # noqa: E402
from vehicle_models.train import load_train  # noqa: E402
from vehicle_models.vehicle import load_vehicle  # noqa: E402

SPEED = kmh_to_ms(193.0)


def acela_scenario(folder: Path, track: Path, power: Path, coach: Path, duration: float) -> str:
    train = load_train("acela")
    lengths = [c.length for c in train.cars]
    kinds = [power if c.name == "power" else coach for c in train.cars]
    lines = [f"name = \"acela-set\"\nstep = 1e-4\nduration = {duration!r}",
             "order = [" + ", ".join(f'"car{k}"' for k in range(8)) + ', "track"]',
             f"[fmu.track]\npath = \"{track}\"\n[fmu.track.parameters]\npreload_speed = {SPEED!r}"]
    front = 300.0
    for k, (fmu, length) in enumerate(zip(kinds, lengths)):
        centre = front - length / 2
        front -= length
        lines.append(f"[fmu.car{k}]\npath = \"{fmu}\"\n[fmu.car{k}.parameters]\nspeed = {SPEED!r}\nx0 = {centre!r}")
        lines.append(f"[[connection]]\nfrom = \"track.instantaneous_compliance\"\nto = \"car{k}.track_compliance\"")
        for i in range(1, 5):
            j = 4 * k + i
            for src, dst in ((f"car{k}.wheel[{i}].force", f"track.wheel[{j}].force"),
                             (f"car{k}.wheel[{i}].position", f"track.wheel[{j}].position"),
                             (f"car{k}.wheel[{i}].static_force", f"track.wheel[{j}].preload_force"),
                             (f"track.wheel[{j}].rail_free_displacement", f"car{k}.wheel[{i}].rail_free_displacement")):
                lines.append(f"[[connection]]\nfrom = \"{src}\"\nto = \"{dst}\"")
    lines.append("[summary]\ncontact_forces = [\"car0.wheel[1].contact_force\"]\n"
                 "rail_deflections = [\"track.wheel[1].rail_displacement\"]")
    lines.append(f"[output]\ndir = \"{folder / 'acela'}\"")
    return "\n\n".join(lines) + "\n"


def local_level(site):
    """The site with its 2.5D subgrade at the local level, the one the kernels take."""
    support = dataclasses.replace(site.support, subgrade=dataclasses.replace(site.support.subgrade, coupled=False))
    return dataclasses.replace(site, support=support)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--duration", type=float, default=2.0)
    p.add_argument("--runs", type=int, default=5, help="unprofiled runs of item 1")
    p.add_argument("--acela-duration", type=float, default=0.05)
    p.add_argument("--soil-duration", type=float, default=0.5)
    p.add_argument("--coupled-duration", type=float, default=0.2)
    p.add_argument("--skip-coupled", action="store_true",
                   help="leave out item 5, whose kernels take some 40 minutes to build when not cached")
    p.add_argument("--items", default="1,2,4,5,6")
    args = p.parse_args()
    items = {int(i) for i in args.items.split(",")}
    site = load_site("kingston-site1")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        start = time.perf_counter()
        track4 = build_track_fmu(site, 4, tmp / "track4.fmu")
        power = build_vehicle_fmu(load_vehicle("acela-power-car"), tmp / "power.fmu")
        print(f"build: track FMU (4 wheels, kernels {track4.kernel.lags} lags x {track4.kernel.offsets.size} "
              f"offsets x {track4.kernel.phases.size} phases) and vehicle FMU in {time.perf_counter() - start:.1f} s")
        if 1 in items:
            bench_one(track4, power, tmp, args)
        if 6 in items:
            bench_ties(power, tmp, args)
        if 2 in items:
            bench_acela(site, power, tmp, args)
        soil = load_site("kingston-site1-fem25d")
        if 4 in items:
            bench_ground("4. soft ground: track FMU of kingston-site1-fem25d at the local level", local_level(soil),
                         "soil4", power, tmp, args.soil_duration)
        if 5 in items and not args.skip_coupled:
            bench_ground("5. the same site at the coupled level", soil, "coupled4", power, tmp, args.coupled_duration)


def bench_one(track4, power, tmp, args):
    text = vehicle_on_track("bench4", track4.path, power, tmp / "out4", SPEED, 20.0, args.duration)
    scenario = load_scenario(write_scenario(tmp / "bench4.toml", text))
    profile = cProfile.Profile()
    profile.enable()
    result = run(scenario, show_progress=False)
    profile.disable()
    s = result.summary()
    print(f"1. one vehicle, 4 wheels, {s['steps']} steps of 1e-4 s: wall {s['wall_s']:.1f} s, "
          f"real-time factor {s['real_time_factor']:.2f} (profiled run)")
    # The machine is a shared virtual one whose speed wanders from run to run: five
    # unprofiled runs show the spread, and the best is what the code can do.
    factors = []
    for _ in range(args.runs):
        s = run(scenario, show_progress=False).summary()
        factors.append(s["real_time_factor"])
        print(f"   unprofiled: wall {s['wall_s']:.1f} s, real-time factor {s['real_time_factor']:.2f}, "
              f"{1e6 * s['wall_s'] / s['steps']:.0f} us per step")
    print(f"   best {min(factors):.2f}, median {np.median(factors):.2f} times real time")
    out = io.StringIO()
    pstats.Stats(profile, stream=out).sort_stats("tottime").print_stats(12)
    print("3. profile of run 1, top functions by own time:")
    print("\n".join([line for line in out.getvalue().splitlines() if line.strip()][:30]))


def bench_ties(power, tmp, args):
    from importlib import resources

    text = (resources.files("fmu_track.sites") / "kingston-site1.toml").read_text()
    (tmp / "ties.toml").write_text(text.replace("[subgrade]", "[[override]]\nfirst = 100\nlast = 102\n"
                                                "[override.ballast]\nstiffness = 7e3\n\n[subgrade]", 1))
    start = time.perf_counter()
    ties = build_track_fmu(load_site(str(tmp / "ties.toml")), 4, tmp / "ties4.fmu")
    print(f"6. three hanging ties (supports 100 to 102): track FMU in {time.perf_counter() - start:.1f} s")
    text = vehicle_on_track("ties4", ties.path, power, tmp / "ties", SPEED, 20.0, args.duration)
    scenario = load_scenario(write_scenario(tmp / "ties4.toml", text))
    for _ in range(max(1, args.runs // 2)):
        s = run(scenario, show_progress=False).summary()
        print(f"   wall {s['wall_s']:.1f} s, real-time factor {s['real_time_factor']:.2f}, "
              f"{1e6 * s['wall_s'] / s['steps']:.0f} us per step, peak rail deflection "
              f"{s['peak_rail_deflection_mm']:.2f} mm")


def bench_acela(site, power, tmp, args):
    track32 = build_track_fmu(site, 32, tmp / "track32.fmu")
    coach = build_vehicle_fmu(load_vehicle("acela-coach"), tmp / "coach.fmu")
    text = acela_scenario(tmp, track32.path, power, coach, args.acela_duration)
    scenario = load_scenario(write_scenario(tmp / "acela.toml", text))
    s = run(scenario, show_progress=False).summary()
    print(f"2. Acela set, 8 vehicle FMUs, 32 wheels on one track FMU, {s['steps']} steps: wall "
          f"{s['wall_s']:.1f} s, {1e3 * s['wall_s'] / s['steps']:.1f} ms per step, real-time factor "
          f"{s['real_time_factor']:.1f}")


def bench_ground(label, site, name, power, tmp, duration):
    """Items 4 and 5: the vehicle on a soft-ground site, its track FMU built first."""
    start = time.perf_counter()
    soil = build_track_fmu(site, 4, tmp / f"{name}.fmu")
    print(f"{label} (kernels {soil.kernel.lags} lags x {soil.kernel.offsets.size} offsets) in "
          f"{time.perf_counter() - start:.1f} s")
    text = vehicle_on_track(name, soil.path, power, tmp / name, SPEED, 20.0, duration)
    s = run(load_scenario(write_scenario(tmp / f"{name}.toml", text)), show_progress=False).summary()
    print(f"   {s['steps']} steps: wall {s['wall_s']:.1f} s, {1e6 * s['wall_s'] / s['steps']:.0f} us per step, "
          f"real-time factor {s['real_time_factor']:.2f}, peak rail deflection {s['peak_rail_deflection_mm']:.2f} mm")


if __name__ == "__main__":
    main()
