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

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from fmu_track.convolution import held_force_response  # noqa: E402
from fmu_track.kernel import build_kernel  # noqa: E402
from fmu_track.moving_load import moving_loads  # noqa: E402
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
        steps = 2 * kernel.lags + int(2 * track.spacing / (speed * dt))
        t, u = held_force_response(kernel, lambda t, v=speed: np.array([v * t]), [1e5], steps)
        u = u[:, 0]
        steady = slice(kernel.lags, None)
        ref = moving_loads(track, [0.0], [1e5], speed).at(speed * t[steady], t[steady])
        print(f"  {speed:g} m/s: peak {1e3 * u[steady].max():.3f} mm against {1e3 * ref.max():.3f} mm "
              f"({100 * (u[steady].max() / ref.max() - 1):+.1f} %), largest difference "
              f"{100 * np.abs(u[steady] - ref).max() / ref.max():.1f} % of the peak")


if __name__ == "__main__":
    main()
