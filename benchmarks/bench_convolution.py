"""The track's convolution step alone: the plain sum against the multirate tail.

    python benchmarks/bench_convolution.py [--soil] [--ties] [--kernel build/cache/kernel-....npz]

For the kernels of kingston-site1 at 1e-4 s (and with --soil those of kingston-site1-fem25d
at the local level, read from build/cache or built, some 200 s; with --kernel any saved
kernel file, such as a coupled-level one from the cache): the multirate levels, the
time of one Convolution.advance (4 wheels moving on at 50 m/s, best of 3 x 2000 steps)
with and without the tail, and the largest difference of the two over a run of wheels
accelerating under forces with 60 and 180 Hz parts and 5 % white noise, relative to the
largest displacement.  With --ties, one advance of the same wheels on kingston-site1 with
three hanging ties under them (supports 82 to 84, their fixed sources: WithDefects), and one
step of the compiled advancer the track FMU calls (without its worker thread).
Figures go to docs/benchmarks.md by hand, with the machine and the date.
"""
import argparse
import sys
import timeit
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench_cosim import local_level  # noqa: E402
from cosim.fmu_build import track_kernel  # noqa: E402
from fmu_track.convolution import Convolution, WithDefects  # noqa: E402
from fmu_track.defects import build_defect_kernel  # noqa: E402
from fmu_track.kernel import Kernel  # noqa: E402
from fmu_track.site import load_site  # noqa: E402


def run(conv, kernel, steps, rng):
    dt = kernel.dt
    t = (np.arange(steps) + 1) * dt
    x = 30.0 + np.array([0.0, -2.9, -14.0, -16.9])[None, :] + (50 * t + 3 * t ** 2)[:, None]
    force = 1e5 * (1 + 0.2 * np.sin(2 * np.pi * 60 * t)[:, None] + 0.1 * np.sin(2 * np.pi * 180 * t + 1)[:, None]
                   + 0.05 * rng.standard_normal(x.shape))
    u, free = np.zeros((steps, 4)), np.zeros((steps, 4))
    conv.start(np.stack([x[0] - 100 * dt, x[0] - 50 * dt]), x[0], np.zeros(4), np.zeros(4))
    for n in range(steps):
        conv.advance(force[n], x[n], u[n], free[n])
    return u, x[-1]


def report(name, kernel):
    tail, plain = Convolution(kernel, 4, multirate=True), Convolution(kernel, 4, multirate=False)
    steps = 3 * kernel.lags
    (a, x), (b, _) = (run(c, kernel, steps, np.random.default_rng(1)) for c in (tail, plain))
    error = np.abs(a - b).max() / np.abs(b).max()
    # Timed as a run goes on: the wheels move on at 50 m/s, so the history spans the table
    # as in a co-simulation (wheels standing still would read one row of it, from cache).
    force, u, free = np.full(4, 1e5), np.zeros(4), np.zeros(4)
    ahead = x[None, :] + 50 * kernel.dt * np.arange(1, 3 * 2000 + 1)[:, None]
    times = {}
    for label, conv in (("plain", plain), ("multirate", tail)):
        steps = iter(ahead)
        times[label] = 1e6 * min(timeit.repeat(lambda c=conv, s=steps: c.advance(force, next(s), u, free),
                                               number=2000, repeat=3)) / 2000
    print(f"{name}: {kernel.lags} lags x {kernel.offsets.size} offsets; levels {tail.levels}")
    print(f"   advance: plain {times['plain']:.1f} us, multirate {times['multirate']:.1f} us; "
          f"largest difference {error:.1e} of the largest displacement")


def report_ties(kernel):
    import dataclasses

    site = load_site("kingston-site1").track()
    tie = dataclasses.replace(site.support, ballast_stiffness=7e3)
    track = dataclasses.replace(site, overrides={m: tie for m in (82, 83, 84)})
    defects = build_defect_kernel(track, kernel)
    force, u, free = np.full(4, 1e5), np.zeros(4), np.zeros(4)
    for label, make in (("periodic", lambda: Convolution(kernel, 4)),
                        ("three hanging ties", lambda: WithDefects(kernel, defects, np.array([82, 83, 84]) * 0.61, 4))):
        conv = make()
        _, x = run(conv, kernel, kernel.lags, np.random.default_rng(1))
        ahead = x[None, :] + 50 * kernel.dt * np.arange(1, 6 * 2000 + 1)[:, None]
        steps = iter(ahead)
        best = 1e6 * min(timeit.repeat(lambda c=conv, s=steps: c.advance(force, next(s), u, free),
                                       number=2000, repeat=3)) / 2000
        # The track FMU's path: one compiled call a step on its arrays in place (no worker).
        at = ahead[3 * 2000 - 1].copy()
        step = conv.advancer(force, at, u, free)
        moves = iter(np.diff(ahead[3 * 2000 - 1:], axis=0))

        def compiled(step=step, at=at, moves=moves):
            at += next(moves)
            step()

        fast = 1e6 * min(timeit.repeat(compiled, number=2000, repeat=3)) / 2000
        print(f"   {label}: advance {best:.1f} us, the compiled step (advancer) {fast:.1f} us")


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--soil", action="store_true")
    p.add_argument("--ties", action="store_true")
    p.add_argument("--kernel", type=Path)
    args = p.parse_args()
    kingston = track_kernel(load_site("kingston-site1"), 1e-4, False)[0]
    report("kingston-site1, 1e-4 s", kingston)
    if args.ties:
        report_ties(kingston)
    if args.soil:
        site = local_level(load_site("kingston-site1-fem25d"))
        report("kingston-site1-fem25d local level, 1e-4 s", track_kernel(site, 1e-4, False)[0])
    if args.kernel:
        report(str(args.kernel), Kernel.load(args.kernel))


if __name__ == "__main__":
    main()
