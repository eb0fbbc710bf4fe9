"""Kernels of the soft 2.5D ground: build time, size, and the time domain against the
frequency-domain moving-load deflection (docs/site-format.md, docs/benchmarks.md).

    python benchmarks/bench_soil_kernels.py [--level coupled|local] [--step 1e-3] [--reach 20]
                                            [--speeds 30,60,80] [--site SITE]

On kingston-site1-fem25d by default, or another 2.5D site (name or file); its 2.5D table is
read from build/cache or built first.
"""
import argparse
import dataclasses
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from cosim.studies import kernel_check  # noqa: E402
from fmu_track.kernel import build_kernel  # noqa: E402
from fmu_track.site import load_site  # noqa: E402


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--level", choices=("coupled", "local"), default="coupled")
    p.add_argument("--step", type=float, default=1e-3)
    p.add_argument("--reach", type=float, default=20.0)
    p.add_argument("--speeds", default="30,60,80")
    p.add_argument("--site", default="kingston-site1-fem25d")
    args = p.parse_args()
    track = load_site(args.site).track()
    if args.level == "local":
        sub = dataclasses.replace(track.support.subgrade, coupled=False)
        track = dataclasses.replace(track, support=dataclasses.replace(track.support, subgrade=sub))
    dt = args.step
    start = time.perf_counter()
    kernel = build_kernel(track, dt, reach=args.reach)
    size = sum(t.nbytes for t in kernel.tables.values()) / 1e6
    print(f"{args.level} level, {dt:g} s, reach {args.reach:g} m: built in {time.perf_counter() - start:.1f} s; "
          f"{kernel.lags} lags ({kernel.memory:.3f} s) x {kernel.offsets.size} offsets, {size:.0f} MB; "
          f"tail {kernel.tail_fraction:.2g}, precursor {kernel.acausal_fraction:.2g}")
    for speed in (float(v) for v in args.speeds.split(",")):
        c = kernel_check(track, kernel, speed)
        print(f"  {speed:g} m/s: peak {1e8 * c.time_domain:.3f} mm against {1e8 * c.frequency_domain:.3f} mm "
              f"({100 * c.peak_difference:+.1f} %), largest difference {100 * c.largest_difference:.1f} % of the peak")

if __name__ == "__main__":
    main()
