"""The 2.5D finite-element subgrade against the analytic half-space and basic identities."""
from pathlib import Path

import numpy as np
import pytest
from closed_forms import halfspace_strip_compliance

from fmu_track.fem25d.element import quad_matrices
from fmu_track.fem25d.material import Soil
from fmu_track.fem25d.mesh import Layer, MeshSpec, build_mesh
from fmu_track.fem25d.model import assemble

CS, RHO, NU, BETA = 150.0, 2000.0, 1 / 3, 0.03
G = RHO * CS**2
SOIL = Soil(2 * G * (1 + NU), NU, RHO, BETA)
FOOTPRINT = 1.31


@pytest.fixture(scope="module")
def halfspace_model():
    # 40 m x 20 m at 6 elements per shear wavelength at 40 Hz, then 40 m of absorbing
    # layers with graded damping and growing elements.
    spec = MeshSpec(half_width=40, depth=20, max_frequency=40, elements_per_wavelength=6,
                    absorbing_thickness=40, fine_width=40, growth=1.08, max_size=3, absorbing_damping=0.6)
    return assemble(build_mesh([Layer(0, 20, SOIL)], FOOTPRINT, spec))


@pytest.mark.parametrize("xi", [0.0, 0.5])
@pytest.mark.parametrize("f", [5.0, 10.0, 20.0, 40.0])
def test_homogeneous_halfspace_matches_the_analytic_solution(halfspace_model, xi, f):
    w = 2 * np.pi * f
    got = halfspace_model.footprint_compliance(xi, w)
    expected = halfspace_strip_compliance(xi, w, G, RHO, NU, BETA, FOOTPRINT)
    assert abs(got / expected - 1) < 0.05


def test_element_matrices_rigid_body_and_symmetry():
    c = SOIL.elasticity(0.0)
    coords = np.array([[0.0, 0.0], [1.5, 0.1], [1.4, 1.2], [-0.1, 0.9]])
    k0, k1, k2, m = quad_matrices(coords, c, RHO)
    assert np.allclose(k0, k0.T) and np.allclose(k2, k2.T) and np.allclose(k1, -k1.T)
    # Rigid translations in y and z strain nothing at xi = 0; u_x translation needs xi.
    for comp in (1, 2):
        t = np.zeros(12)
        t[comp::3] = 1.0
        assert np.abs(k0 @ t).max() < 1e-9 * np.abs(k0).max()
    tx = np.zeros(12)
    tx[0::3] = 1.0
    assert np.abs(k0 @ tx).max() < 1e-9 * np.abs(k0).max()
    area = 0.5 * abs(np.dot(coords[:, 0], np.roll(coords[:, 1], -1)) - np.dot(coords[:, 1], np.roll(coords[:, 0], -1)))
    assert np.isclose(m.sum(), 3 * RHO * area)


def test_compliance_is_even_in_wavenumber(halfspace_model):
    w = 2 * np.pi * 12.0
    assert np.isclose(halfspace_model.footprint_compliance(0.7, w), halfspace_model.footprint_compliance(-0.7, w), rtol=1e-8)


def test_reduced_table_matches_direct_solves_at_random_points(halfspace_model):
    # The fast route against one sparse factorisation per point, at 20 random (xi, omega)
    # inside the table, three of them on the Rayleigh ridge omega = c_R xi.
    from fmu_track.fem25d.table import build_table, wavenumber_grid

    omega_max = 2 * np.pi * 40
    table = build_table(halfspace_model, wavenumber_grid(0.2, 2.0, 6), omega_max)
    rng = np.random.default_rng(7)
    points = [(rng.uniform(0.21, 1.9), rng.uniform(1.0, omega_max)) for _ in range(17)]
    c_r = 0.9325 * CS  # Rayleigh speed for nu = 1/3
    points += [(x, c_r * x) for x in (0.4, 0.9, 1.6)]
    for xi, w in points:
        direct = halfspace_model.footprint_compliance(xi, w)
        assert abs(table(xi, w) / direct - 1) < 0.01, (xi, w)
    # Symmetries the table applies.
    assert np.isclose(table(-0.5, 100.0), table(0.5, 100.0))
    assert np.isclose(table(0.5, -100.0), np.conj(table(0.5, 100.0)))


class _LorentzTable:
    """H(xi) = 1 / (a^2 + xi^2)^2, whose inverse transform is (1 + a|x|) e^{-a|x|} / (4 a^3)."""

    band = 100.0

    def __init__(self, a):
        self.a = a

    def __call__(self, xi, omega, causal=False):
        xi, omega = np.broadcast_arrays(np.asarray(xi, float), np.asarray(omega, float))
        return 1 / (self.a**2 + xi**2) ** 2 + 0j * omega


def _subgrade_with(table, spacing=0.6):
    from fmu_track.fem25d.subgrade import Fem25dSubgrade

    # The closed-form tables stand for the compliance as the table gives it; the damping
    # law is the table's business (test_the_causal_ground_obeys_kramers_kronig).
    sub = Fem25dSubgrade((Layer(0, 20, SOIL),), (), MeshSpec(), 1.31, 1e-9, spacing, causal=False)
    sub.__dict__["table"] = table  # the cached_property, set without computing
    return sub


def _kramers_kronig_loss(real, omega, top):
    """Im H(omega) that causality requires of Re H (e^{+i omega t}: H analytic for
    Im omega < 0): (2 omega / pi) PV int_0^inf Re H(w) / (w^2 - omega^2) dw, on a fine
    grid with the pole subtracted, plus the tail beyond `top`, where Re H falls as
    -c / w^2."""
    w = np.concatenate([np.linspace(0, 20 * omega + 1000, 200001), np.geomspace(20 * omega + 1000, top, 20001)[1:]])
    r, r0 = real(w), real(np.array([omega]))[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        f = (r - r0) / (w * w - omega * omega)
    bad = ~np.isfinite(f)  # a grid point on the pole: the smooth integrand's neighbour
    f[bad] = np.interp(w[bad], w[~bad], f[~bad])
    pv = np.trapezoid(f, w) + r0 * np.log(abs((top - omega) / (top + omega))) / (2 * omega)
    c = -real(np.array([top]))[0] * top**2
    tail = -c * (1 / (3 * top**3) + omega**2 / (5 * top**5))  # int_top^inf -c / w^4 (1 + omega^2 / w^2) dw
    return 2 * omega / np.pi * (pv + tail)


def test_the_causal_ground_obeys_kramers_kronig(halfspace_model):
    # The footprint compliance of one wavenumber, hysteretic and causal (the site default).
    # Causality ties the loss to the real part; checked by the Hilbert transform, an
    # independent route, at frequencies across the band and beyond.
    from fmu_track.fem25d.reduced import reduce_wavenumber

    sweep = reduce_wavenumber(halfspace_model, 0.5, 2 * np.pi * 50)
    top = 2 * np.pi * 5e4
    real = lambda w: sweep.compliance(w, causal=True).real
    scale = np.abs(sweep.compliance(np.linspace(0, 2 * np.pi * 50, 500))).max()
    for f in (0.5, 3.0, 11.0, 24.0, 47.0, 200.0):
        w = 2 * np.pi * f
        causal, hysteretic = sweep.compliance(w, causal=True), sweep.compliance(w)
        assert abs(_kramers_kronig_loss(real, w, top) - causal.imag) < 2e-3 * scale, f
        assert causal.real == pytest.approx(hysteretic.real, rel=1e-12)  # the real part is kept
        assert causal.imag <= 0  # passive: the ground takes energy
    # The hysteretic loss is not what causality asks: near rest it is 2 beta of the
    # compliance where causality wants next to none.
    w = 2 * np.pi * 0.5
    assert abs(_kramers_kronig_loss(real, w, top) - sweep.compliance(w).imag) > 1.5 * BETA * abs(sweep.compliance(w))
    # At rest the causal ground has no loss; the hysteretic one has 2 beta.
    assert sweep.compliance(0.0, causal=True).imag == pytest.approx(0.0, abs=1e-12 * scale)
    assert sweep.compliance(0.0).imag == pytest.approx(-2 * BETA * abs(sweep.compliance(0.0)), rel=0.2)


@pytest.mark.parametrize("xi0", [0.0, 0.7, 3.0, -2.2])
def test_bloch_compliance_is_the_lattice_sum_of_the_soil_influence(xi0):
    # Coupled level: (1/d) sum_k H(xi0 + 2 pi k / d) must equal the soil compliance
    # sum_p C(p d) e^{i xi0 p d} summed in space over the neighbouring supports.
    a, d = 1.5, 0.6
    sub = _subgrade_with(_LorentzTable(a), d)
    p = np.arange(-400, 401)
    x = np.abs(p * d)
    lattice = np.sum((1 + a * x) * np.exp(-a * x) / (4 * a**3) * np.exp(1j * xi0 * p * d))
    got = sub.bloch_compliance(np.array(5.0), np.array(xi0))
    assert abs(got / lattice - 1) < 2e-4


def test_local_level_is_the_single_footprint_compliance():
    # C(0) = (1/pi) int_0^inf H d xi = 1 / (4 a^3) for the Lorentzian squared.
    a = 1.5
    sub = _subgrade_with(_LorentzTable(a))
    assert abs(sub.point_compliance([3.0])[0] * 4 * a**3 - 1) < 1e-3


class _WaveTable:
    """H(xi, omega) = 1 / (a^2 + xi^2 - omega^2 / c^2)^2: ground with one wave speed c."""

    omega_max, band = 40.0, 60.0

    def __init__(self, a, c):
        self.a, self.c = a, c

    def __call__(self, xi, omega, causal=False):
        xi, omega = np.broadcast_arrays(np.asarray(xi, float), np.asarray(omega, float))
        return 1 / (self.a**2 + xi**2 - omega**2 / self.c**2) ** 2 + 0j


@pytest.mark.parametrize("speed,omega", [(0.0, 0.0), (20.0, 0.0), (40.0, 0.0), (48.0, 0.0), (30.0, 5.0), (45.0, 30.0)])
def test_the_dissertation_level_is_the_footprint_under_a_moving_load(speed, omega):
    """C_v(omega) = 1/(2 pi) int H(xi, omega + xi v) d xi.  Along that line the denominator
    of _WaveTable is A xi^2 + B xi + C, whose integral is closed: C_v = 2 A / (4 A C - B^2)^1.5,
    which grows as 1 / sqrt(1 - v^2 / c^2) toward the ground's wave speed."""
    import dataclasses

    a, c = 1.5, 50.0
    sub = dataclasses.replace(_subgrade_with(_WaveTable(a, c)), coupled=False, dissertation=True)
    sub.__dict__["table"] = _WaveTable(a, c)
    A, B, C = 1 - speed**2 / c**2, -2 * omega * speed / c**2, a**2 - omega**2 / c**2
    exact = 2 * A / (4 * A * C - B**2) ** 1.5
    assert sub.moving_compliance([omega], speed)[0] == pytest.approx(exact, rel=1e-3)
    moving = sub.at_speed(speed)
    assert moving.speed == speed and moving.table is sub.table
    if omega == 0.0:
        # The two half-lines are each other's conjugates: a real stiffness at rest.
        assert moving.impedance(np.array([0.0]))[0] == pytest.approx(1 / exact, rel=1e-3)
        assert moving.impedance(np.array([0.0]))[0].imag == 0.0
    if speed == 0.0:
        w = np.array([0.0, 3.0, 40.0])
        local = dataclasses.replace(sub, dissertation=False)
        local.__dict__["table"] = sub.table
        assert np.allclose(moving.impedance(w), local.impedance(w), rtol=1e-12)


def test_the_dissertation_level_refuses_a_time_domain_kernel_and_the_other_levels_ignore_speed(tmp_path):
    import dataclasses

    from fmu_track.kernel import build_kernel
    from fmu_track.site import load_site

    site = load_site("kingston-site1-fem25d")
    ground = site.support.subgrade
    assert ground.at_speed(60.0) is ground  # the coupled level: the speed enters by the Bloch wavenumber
    text = (Path(__file__).parent.parent / "fmu_track" / "sites" / "kingston-site1-fem25d.toml").read_text()
    assert text.count('level = "coupled"') == 1
    (tmp_path / "site.toml").write_text(text.replace('level = "coupled"', 'level = "dissertation"'))
    read = load_site(str(tmp_path / "site.toml")).support.subgrade
    assert read.dissertation and not read.coupled and read.key() == ground.key()  # the same table
    (tmp_path / "site.toml").write_text(text.replace('level = "coupled"', 'level = "coupled"\ndamping_law = "hysteretic"'))
    read = load_site(str(tmp_path / "site.toml")).support.subgrade
    assert not read.causal and ground.causal and read.key() == ground.key()  # the law is applied to the same table
    sub = dataclasses.replace(ground, coupled=False, dissertation=True)
    sub.__dict__["table"] = _WaveTable(1.5, 50.0)
    moving = dataclasses.replace(site, support=dataclasses.replace(site.support, subgrade=sub))
    track = moving.track(40.0)
    assert track.support.subgrade.speed == 40.0 and moving.track().support.subgrade is sub
    with pytest.raises(ValueError, match="level is 'dissertation'.*no impulse response"):
        build_kernel(track, 1e-3)


class _HystereticTable:
    """A footprint compliance with hysteretic loss: 1 / ((a^2 + xi^2)^2 (1 + 0.1 i) - omega^2 / 1e4)."""

    omega_max = 2 * np.pi * 20.0
    band = 2 * np.pi * 26.0

    def __call__(self, xi, omega, causal=False):
        xi, omega = np.broadcast_arrays(np.asarray(xi, float), np.asarray(omega, float))
        return 1 / ((1.5**2 + xi**2) ** 2 * (1 + 0.1j) - omega**2 / 1e4)


def test_local_impedance_is_real_at_rest_and_a_dashpot_above_the_mesh():
    from fmu_track.fem25d.subgrade import LOW_FREQUENCY

    sub = _subgrade_with(_HystereticTable())
    exact = 1 / sub.point_compliance(2 * np.pi * np.array([0.0, 5.0, 12.0, 20.0]))
    k = sub.impedance(2 * np.pi * np.array([0.0, 5.0, 12.0, 20.0]))
    assert k[0].imag == 0.0 and k[0].real == pytest.approx(exact[0].real, rel=1e-9)
    # In the band the loss is the section's, but for the fade below LOW_FREQUENCY.
    fade = 5.0 / np.hypot(5.0, LOW_FREQUENCY)
    assert k[1] == pytest.approx(exact[1].real + 1j * exact[1].imag * fade, rel=1e-6)
    assert np.allclose(k[2:], exact[2:].real + 1j * exact[2:].imag * (12.0, 20.0) / np.hypot((12.0, 20.0), LOW_FREQUENCY),
                       rtol=1e-6)
    # Above the table's margin: the spring and dashpot of 20 Hz (read from the tabulated
    # compliance, which interpolates to about 1e-6).
    w = 2 * np.pi * np.array([30.0, 300.0])
    spring, dashpot = exact[3].real, exact[3].imag / (2 * np.pi * 20.0)
    assert np.allclose(sub.impedance(w), spring + 1j * w * dashpot * w / np.hypot(w, 2 * np.pi * LOW_FREQUENCY), rtol=1e-5)
    assert np.allclose(sub.impedance(-w), sub.impedance(w).conj())


def rayleigh_speed(cs: float, nu: float) -> float:
    """Root of the exact Rayleigh equation (2 - x)^2 = 4 sqrt(1 - x) sqrt(1 - k x),
    x = (c / c_s)^2, k = (c_s / c_p)^2."""
    from scipy.optimize import brentq

    k = (1 - 2 * nu) / (2 * (1 - nu))
    f = lambda x: (2 - x) ** 2 - 4 * np.sqrt(1 - x) * np.sqrt(1 - k * x)
    return cs * np.sqrt(brentq(f, 0.5, 0.999999))


@pytest.mark.slow
def test_light_beam_on_a_halfspace_has_its_critical_speed_at_the_rayleigh_speed(tmp_path):
    from fmu_track.fem25d.subgrade import Fem25dSubgrade
    from fmu_track.moving_load import moving_loads
    from fmu_track.rail import Rail
    from fmu_track.support import SupportChain
    from fmu_track.track import Track

    spec = MeshSpec(half_width=40, depth=20, max_frequency=40, elements_per_wavelength=6,
                    absorbing_thickness=40, fine_width=40, growth=1.08, max_size=3, absorbing_damping=0.6)
    d = 0.3
    ground = Fem25dSubgrade((Layer(0, 20, SOIL),), (), spec, 1.0, d, d, coupled=True,
                            xi_max=20.0, cache_dir=str(tmp_path))
    # A light, flexible beam on stiff supports: the ground alone sets the critical speed.
    chain = SupportChain(1e10, 0.0, 1e-3, 1e12, 0.0, 1e-3, ground)
    track = Track(Rail(2.1e11, 1e-8, 1.0), d, chain)
    c_r = rayleigh_speed(CS, NU)
    ratios = np.array([0.8, 0.9, 0.95, 1.0, 1.05, 1.1, 1.25])
    peaks = [moving_loads(track, [0.0], [1e4], r * c_r, bay_points=2).peak()["deflection"] for r in ratios]
    top = int(np.argmax(peaks))
    assert ratios[top] in (0.95, 1.0, 1.05)
    # Rising up to the critical speed, falling after it up to 1.1 c_R.  At 1.25 c_R, above
    # the shear-wave speed, the deflection rises again by 2 % (1.635 against 1.599 mm at
    # 1.1 c_R, measured 2026-12-13 and the same at the commit that added this test).
    # Whether that is the mesh (supersonic fields need more than 6 elements per
    # wavelength, docs/validation.md) or the physics is not settled, so only its staying
    # below the peak (the argmax above) is asserted there.
    near = ratios <= 1.1
    rising, falling = np.diff(np.array(peaks)[near][:top + 1]), np.diff(np.array(peaks)[near][top:])
    assert np.all(rising > 0) and np.all(falling < 0)


def test_soil_reciprocity_between_two_surface_points(halfspace_model):
    # Vertical response at B to a vertical force at A equals that at A to a force at B.
    model = halfspace_model
    surf = model.mesh.surface_nodes()
    a, b = surf[3], surf[40]
    ia, ib = (np.searchsorted(model.free, 3 * n + 2) for n in (a, b))
    for xi, w in ((0.0, 30.0), (0.6, 90.0), (1.7, 200.0)):
        ea = np.zeros(model.size)
        eb = np.zeros(model.size)
        ea[ia], eb[ib] = 1.0, 1.0
        u_a = model.solve(xi, w, ea)
        u_b = model.solve(xi, w, eb)
        assert abs(u_a[ib] - u_b[ia]) <= 1e-8 * abs(u_a[ib])


def test_domain_size_does_not_change_the_compliance():
    # With graded-damping layers two domain sizes agree (DESIGN 2.3: within 0.5 %
    # from 12 to 20 Hz on 40 x 20 and 60 x 30 m); mesh at 6 elements per wavelength.
    common = dict(max_frequency=20, elements_per_wavelength=6, absorbing_thickness=40, growth=1.08, max_size=3)
    # The same elements where the domains overlap, so only the domain size differs.
    small = assemble(build_mesh([Layer(0, 20, SOIL)], FOOTPRINT, MeshSpec(half_width=40, depth=20, fine_width=40, fine_depth=20, **common)))
    large = assemble(build_mesh([Layer(0, 30, SOIL)], FOOTPRINT, MeshSpec(half_width=60, depth=30, fine_width=60, fine_depth=30, **common)))
    for f in (12.0, 16.0, 20.0):
        for xi in (0.2, 0.8):
            h_small = small.footprint_compliance(xi, 2 * np.pi * f)
            h_large = large.footprint_compliance(xi, 2 * np.pi * f)
            assert abs(h_small / h_large - 1) < 0.005, (f, xi)


def test_mesh_refinement_converges_toward_the_halfspace():
    w, xi = 2 * np.pi * 10, 0.4
    expected = halfspace_strip_compliance(xi, w, G, RHO, NU, BETA, FOOTPRINT)
    errors = []
    for per_wavelength in (4, 6, 9):
        spec = MeshSpec(half_width=40, depth=20, max_frequency=40, elements_per_wavelength=per_wavelength,
                        absorbing_thickness=40, fine_width=40, growth=1.08, max_size=3)
        model = assemble(build_mesh([Layer(0, 20, SOIL)], FOOTPRINT, spec))
        errors.append(abs(model.footprint_compliance(xi, w) / expected - 1))
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 0.03


def test_cache_detects_stale_and_damaged_tables(tmp_path):
    from fmu_track.fem25d.reduced import ReducedSweep
    from fmu_track.fem25d.subgrade import load_table, save_table
    from fmu_track.fem25d.table import ComplianceTable

    sweeps = tuple(ReducedSweep(x, (1.0,), np.array([100.0 + 1j, 400.0 + 5j]), np.array([1e-6 + 0j, 2e-7j]), 1e-4)
                   for x in (0.1, 0.2, 0.4, 0.8))
    table = ComplianceTable(sweeps, 50.0, 65.0)
    path = tmp_path / "t.npz"
    save_table(table, path, "key-a")
    back = load_table(path, "key-a")
    assert np.allclose(back(0.3, 20.0), table(0.3, 20.0))
    with pytest.raises(ValueError, match="stale cache"):
        load_table(path, "key-b")
    data = dict(np.load(path))
    data["poles_2"] = data["poles_2"] * 1.01  # a silently changed table
    np.savez(path, **data)
    with pytest.raises(ValueError, match="damaged cache"):
        load_table(path, "key-a")
    path.write_bytes(path.read_bytes()[:100])  # a truncated file
    with pytest.raises(ValueError, match="unreadable cache"):
        load_table(path, "key-a")


def test_packaged_fem25d_sites_load_with_their_sections():
    from fmu_track.fem25d.subgrade import Fem25dSubgrade
    from fmu_track.site import load_site

    for name in ("kingston-site1-fem25d", "kingston-site2-fem25d"):
        sub = load_site(name).support.subgrade
        assert isinstance(sub, Fem25dSubgrade) and sub.coupled and sub.causal
        mesh = build_mesh(list(sub.layers), sub.footprint_length, sub.spec, sub.blocks)
        # Air beside the embankment is removed: no element centre above the swamp there.
        centre = mesh.nodes[mesh.elements].mean(axis=1)
        assert not np.any((centre[:, 0] > 12.0) & (centre[:, 1] < 2.4))
        assert min(s.shear_wave_speed for s in mesh.soils) < 40  # the swamp is in the section


def test_dask_cluster_gives_the_same_table_as_local_processes():
    distributed = pytest.importorskip("distributed")
    from fmu_track.fem25d.executors import executor_for
    from fmu_track.fem25d.table import build_table

    spec = MeshSpec(half_width=20, depth=10, max_frequency=10, absorbing_thickness=20, fine_width=20, growth=1.1, max_size=3)
    model = assemble(build_mesh([Layer(0, 10, SOIL)], FOOTPRINT, spec))
    xi = np.array([0.2, 0.5, 1.0])
    here = build_table(model, xi, 2 * np.pi * 10)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        pool = executor_for(model, cluster.scheduler_address)
        try:
            there = build_table(model, xi, 2 * np.pi * 10, executor=pool)
        finally:
            pool.shutdown()
    local = executor_for(model, "local")
    try:
        procs = build_table(model, xi, 2 * np.pi * 10, executor=local)
    finally:
        local.shutdown()
    probe = np.linspace(0, 2 * np.pi * 10, 50)
    for a, b, c in zip(here.sweeps, there.sweeps, procs.sweeps):
        assert np.allclose(a.compliance(probe), b.compliance(probe), rtol=1e-10)
        assert np.allclose(a.compliance(probe), c.compliance(probe), rtol=1e-10)


@pytest.fixture(scope="module")
def layered_model():
    # A 4 m soft layer (c_s 100 m/s) over stiffer ground (c_s 250 m/s) down through the
    # bottom absorbing layer.
    soft = Soil(2 * 1800 * 100.0**2 * 1.35, 0.35, 1800.0, 0.04)
    stiff = Soil(2 * 2000 * 250.0**2 * 1.3, 0.3, 2000.0, 0.03)
    # 18 elements per shear wavelength at 40 Hz: bilinear elements are stiff; at the top
    # of the band they are 27 % off here at 6 per wavelength, 9 % at 10, 5.5 % at 14.
    spec = MeshSpec(half_width=40, depth=20, max_frequency=40, elements_per_wavelength=18,
                    absorbing_thickness=40, fine_width=40, growth=1.08, max_size=3, absorbing_damping=0.6)
    return assemble(build_mesh([Layer(0, 4, soft), Layer(4, 20, stiff)], FOOTPRINT, spec)), soft, stiff


@pytest.mark.parametrize("xi,f", [(0.0, 5.0), (0.3, 10.0), (0.8, 20.0), (0.5, 30.0), (1.5, 40.0)])
def test_layered_ground_matches_the_direct_stiffness_solution(layered_model, xi, f):
    from closed_forms import layered_strip_compliance

    model, soft, stiff = layered_model
    w = 2 * np.pi * f
    layers = [(4.0, soft.shear_modulus, soft.poisson_ratio, soft.density, soft.damping_ratio)]
    halfspace = (stiff.shear_modulus, stiff.poisson_ratio, stiff.density, stiff.damping_ratio)
    expected = layered_strip_compliance(xi, w, layers, halfspace, FOOTPRINT)
    assert abs(model.footprint_compliance(xi, w) / expected - 1) < 0.05


@pytest.mark.slow
def test_soil_surface_receptance_matches_the_analytic_halfspace(tmp_path):
    # Surface displacement beside the track for the interface load on a homogeneous
    # half-space, against the analytic kernel integrated over both horizontal wavenumbers.
    from closed_forms import halfspace_surface_vertical

    from fmu_track.fem25d.subgrade import Fem25dSubgrade
    from fmu_track.fem25d.surface import surface_receptance

    spec = MeshSpec(half_width=40, depth=20, max_frequency=40, elements_per_wavelength=6,
                    absorbing_thickness=40, fine_width=40, growth=1.08, max_size=3, absorbing_damping=0.6)
    width = 0.6
    ground = Fem25dSubgrade((Layer(0, 20, SOIL),), (), spec, FOOTPRINT, width, 0.6, cache_dir=str(tmp_path))
    f, receivers = 10.0, np.array([4.0, 8.0, 12.0])
    got = surface_receptance(ground, [f], receivers)[0]
    w = 2 * np.pi * f
    ks = w / CS
    xi = np.linspace(-12, 12, 1201)
    eta = np.concatenate([np.linspace(-12, -2 * ks, 300), np.linspace(-2 * ks, 2 * ks, 1201)[1:-1], np.linspace(2 * ks, 12, 300)])
    xx, ee = np.meshgrid(xi, eta, indexing="ij")
    kernel = halfspace_surface_vertical(np.hypot(xx, ee), w, G, RHO, NU, BETA)
    load = 2 * np.sinc(ee * FOOTPRINT / np.pi) * np.sinc(xx * width / (2 * np.pi))  # 1 N under each rail
    for y, value in zip(receivers, got):
        expected = np.trapezoid(np.trapezoid(kernel * load * np.exp(-1j * ee * y), eta, axis=1), xi) / (4 * np.pi**2)
        assert abs(value / expected - 1) < 0.05, (y, value, expected)
