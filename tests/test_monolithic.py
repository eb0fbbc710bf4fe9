"""The co-simulation against a monolithic reference: the same vehicle and track models in
one loop, no FMI, at a 2.5e-5 s step with the full 4 x 4 instantaneous compliance and the
forces held at the mid-step positions, over a dipped weld (the classic P2 force test).
The co-simulation runs the FMUs under the fmpy master.

Measured (2026-12-13): reference peak 137.7 kN; co-simulation at 1e-4 s -0.11 %, 2e-4 s
-0.40 %, 4e-4 s +0.63 %, 8e-4 s +2.0 % (stable, but outside 1 %).  So 4e-4 s is the largest
step tested that stays within 1 %; the product's default is 1e-4 s.
"""
import numpy as np
import pytest

from cosim.coupling import vehicle_on_track, write_scenario
from cosim.fmu_build import build_track_fmu, build_vehicle_fmu
from cosim.master import run
from cosim.scenario import load_scenario
from fmu_track.convolution import Convolution, WithDefects
from fmu_track.defects import baseline, build_defect_kernel, defect_supports
from fmu_track.kernel import build_kernel
from fmu_track.site import load_site
from vehicle_models.dynamics import Motion, VehicleDynamics
from vehicle_models.irregularity import Irregularity
from vehicle_models.vehicle import load_vehicle

SPEED = 40.0
X0 = 20.0
DURATION = 0.3


def dipped_weld() -> Irregularity:
    """A 0.3 mm deep, 0.6 m long cosine dip (positive down) 8 m ahead of the leading wheel."""
    x = np.arange(0.0, 60.0, 0.005)
    centre, length, depth = 35.0, 0.6, 3e-4
    r = np.where(np.abs(x - centre) < length / 2, depth / 2 * (1 + np.cos(2 * np.pi * (x - centre) / length)), 0.0)
    return Irregularity(x, r, "dipped weld 0.3 mm x 0.6 m at x = 35 m")


def monolithic(dt: float, site=None, irregularity=None) -> tuple[float, float]:
    """Peak contact force (N) and peak rail displacement under the wheels (m) of the
    reference loop; a site with overridden supports runs them as the FMU does, as fixed
    sources (fmu_track.defects), whose scheme is held to the exact track in test_defects."""
    site = site or load_site("kingston-site1")
    track = site.track()
    kernel = build_kernel(baseline(track), dt, reach=10.0)
    vehicle = load_vehicle("acela-power-car")
    dyn = VehicleDynamics(vehicle, dt, Motion(X0, SPEED), irregularity=irregularity)
    supports = defect_supports(track)
    if supports.size:
        conv = WithDefects(kernel, build_defect_kernel(track, kernel), supports * track.spacing, 4)
    else:
        conv = Convolution(kernel, 4)
    x = dyn.wheel_positions()
    for m in range(conv.lags * (2 if supports.size else 1), 0, -1):  # as the track FMU preloads
        conv.push(dyn.static_wheel_forces, x - SPEED * (m - 0.5) * dt)
    # At rest on the rail as it is under the static loads: the free displacement and the
    # response within one step to the loads themselves.
    dyn.equilibrate(conv.response("displacement", x, ahead=1) + conv.one_step_compliance(x, x) @ dyn.static_wheel_forces)
    peak = deflection = 0.0
    for _ in range(int(round(DURATION / dt))):
        # The full one-step compliance between the wheels, at their places in the bay.
        c = conv.one_step_compliance(x, x)
        dyn.compliance = (c + c.T) / 2
        mid = dyn.wheel_positions() + SPEED * dt / 2
        force = dyn.step(conv.response("displacement", x + SPEED * dt, ahead=1))
        conv.push(force, mid)
        x = dyn.wheel_positions()
        peak = max(peak, float(dyn.contact_force.max()))
        deflection = max(deflection, float(conv.response("displacement", x).max()))
    return peak, deflection


@pytest.mark.slow
def test_cosimulation_agrees_with_the_monolithic_reference(tmp_path):
    reference, _ = monolithic(2.5e-5, irregularity=dipped_weld())
    site = load_site("kingston-site1")
    vehicle_fmu = build_vehicle_fmu(load_vehicle("acela-power-car"), tmp_path / "vehicle.fmu", dipped_weld())
    cases = [(1e-4, 0.01, "gauss-seidel"), (2e-4, 0.01, "gauss-seidel"), (4e-4, 0.01, "gauss-seidel"),
             (8e-4, 0.05, "gauss-seidel"), (1e-4, 0.01, "jacobi"), (2e-4, 0.01, "jacobi")]
    for step, tolerance, algorithm in cases:
        track = build_track_fmu(site, 4, tmp_path / f"track-{step:g}.fmu", step)
        text = vehicle_on_track(f"weld-{step:g}", track.path, vehicle_fmu, tmp_path / "out", SPEED, X0, DURATION, step,
                                algorithm)
        result = run(load_scenario(write_scenario(tmp_path / f"weld-{step:g}.toml", text)), show_progress=False)
        peak = max(result.column("vehicle", f"wheel[{i}].contact_force").max() for i in range(1, 5))
        static = result.column("vehicle", "wheel[1].contact_force")[0]
        assert peak > 1.2 * static  # the weld does excite the wheel
        assert abs(peak / reference - 1) < tolerance, (step, algorithm, peak, reference)


@pytest.mark.slow
def test_cosimulation_over_a_hanging_tie_agrees_with_the_monolithic_reference(tmp_path):
    """The power car on a smooth rail over a hanging tie (support 46, 28.06 m: each wheel
    passes it), the tie's ballast gone: the track FMU's fixed sources under the fmpy master
    at 1e-4 s, Gauss-Seidel and Jacobi, against the monolithic loop at 2.5e-5 s with the same
    fixed sources."""
    from defect_sites import hanging_tie_site

    site = hanging_tie_site(tmp_path, 46)
    reference, sag = monolithic(2.5e-5, site)
    _, smooth_sag = monolithic(1e-4)
    assert sag > 1.3 * smooth_sag  # the rail sags further over the tie
    vehicle_fmu = build_vehicle_fmu(load_vehicle("acela-power-car"), tmp_path / "vehicle.fmu")
    track = build_track_fmu(site, 4, tmp_path / "track.fmu", 1e-4)
    for algorithm in ("gauss-seidel", "jacobi"):
        text = vehicle_on_track("tie", track.path, vehicle_fmu, tmp_path / "out", SPEED, X0, DURATION, 1e-4, algorithm)
        result = run(load_scenario(write_scenario(tmp_path / f"tie-{algorithm}.toml", text)), show_progress=False)
        peak = max(result.column("vehicle", f"wheel[{i}].contact_force").max() for i in range(1, 5))
        deflection = max(result.column("track", f"wheel[{i}].rail_displacement").max() for i in range(1, 5))
        assert abs(peak / reference - 1) < 0.01, algorithm
        assert abs(deflection / sag - 1) < 0.01, algorithm
