"""Closed-form answers for the tests, written independently of the package under test.

Each solves a continuous beam on a foundation, EI w'''' - N w'' ... by residues of its
wavenumber integral with numpy's polynomial roots: no code from fmu_track is used.
"""
import numpy as np


def winkler_static(ei: float, k: float, p: float = 1.0) -> float:
    """Hetenyi: peak deflection P lambda / (2 k), lambda = (k / 4 EI)^(1/4)."""
    lam = (k / (4 * ei)) ** 0.25
    return p * lam / (2 * k)


def harmonic_point_receptance(ei: float, m: float, k: float, c: float, omega: float) -> complex:
    """w(0) for EI w'''' + m w_tt + c w_t + k w = delta(x) e^{i omega t} on an infinite beam.

    w(x) = 1/(2 pi) int e^{-i xi x} / D(xi) d xi with D = EI xi^4 + k + i omega c - m omega^2;
    at x = 0+ close in the lower half plane.
    """
    d0 = k + 1j * omega * c - m * omega**2
    roots = np.roots([ei, 0, 0, 0, d0])
    lower = roots[roots.imag < 0]
    return complex(np.sum(-1j / (4 * ei * lower**3)))


def moving_load_deflection(ei: float, m: float, k: float, c: float, v: float, s: np.ndarray) -> np.ndarray:
    """Steady deflection w(s), s = x - v t, under a unit load moving at v on a beam on a
    viscoelastic foundation: EI w'''' + m v^2 w'' - c v w' + k w = delta(s).

    With w(s) = 1/(2 pi) int e^{-i xi s} / D(xi) d xi, D = EI xi^4 - m v^2 xi^2 + i c v xi + k;
    s > 0 closes below, s < 0 above.
    """
    roots = np.roots([ei, 0, -m * v * v, 1j * c * v, k])
    dd = lambda x: 4 * ei * x**3 - 2 * m * v * v * x + 1j * c * v
    w = np.zeros(s.shape, dtype=complex)
    for r in roots:
        if r.imag < 0:
            w[s > 0] += -1j * np.exp(-1j * r * s[s > 0]) / dd(r)
        else:
            w[s <= 0] += 1j * np.exp(-1j * r * s[s <= 0]) / dd(r)
    return w.real


def critical_speed(ei: float, m: float, k: float) -> float:
    """v_cr = (4 k EI / m^2)^(1/4) of the undamped beam on a Winkler foundation."""
    return (4 * k * ei / m**2) ** 0.25


def halfspace_surface_vertical(k, omega, shear_modulus, density, poisson, damping):
    """Vertical surface displacement (down) of a homogeneous half-space under a unit
    vertical surface point load, in the 2D horizontal wavenumber domain, k = |(xi, eta)|:

        u_z = k_s^2 alpha / (mu (4 k^2 alpha beta - (2 k^2 - k_s^2)^2)),
        alpha = sqrt(k^2 - k_p^2), beta = sqrt(k^2 - k_s^2),

    hysteretic damping mu -> mu (1 + 2 i damping); principal roots (Re >= 0) select the
    outgoing, decaying waves for omega > 0.  Static limit (1 - nu) / (mu k) (Boussinesq).
    """
    mu = shear_modulus * (1 + 2j * damping)
    lam_2mu = mu * 2 * (1 - poisson) / (1 - 2 * poisson)
    ks2 = density * omega**2 / mu
    kp2 = density * omega**2 / lam_2mu
    k2 = k * k
    alpha = np.sqrt(k2 - kp2 + 0j)
    beta = np.sqrt(k2 - ks2 + 0j)
    return ks2 * alpha / (mu * (4 * k2 * alpha * beta - (2 * k2 - ks2) ** 2))


def halfspace_strip_compliance(xi, omega, shear_modulus, density, poisson, damping, half_width):
    """Footprint-averaged vertical compliance at wavenumber xi of a half-space under a
    uniform vertical strip load of total 2 on |y| < half_width (the symmetric pair of
    half-footprints), averaged over the strip: (2 / pi) int_0^inf U(sqrt(xi^2 + eta^2))
    sinc^2(eta b) d eta, by adaptive quadrature."""
    from scipy.integrate import quad

    b = half_width

    def f(eta, part):
        k = np.hypot(xi, eta)
        s = np.sinc(eta * b / np.pi) ** 2
        val = halfspace_surface_vertical(k, omega, shear_modulus, density, poisson, damping) * s
        return val.real if part == 0 else val.imag

    ks = omega * np.sqrt(density / shear_modulus)
    top = 400.0 / b + 4 * ks
    breaks = np.unique(np.concatenate([[0.0, 0.5 * ks, 0.9 * ks, 1.2 * ks, 2 * ks], np.linspace(2 * ks + 1e-9, top, 200)]))
    total = 0j
    for a, c in zip(breaks[:-1], breaks[1:]):
        for part in (0, 1):
            v = quad(f, a, c, args=(part,), limit=200, epsabs=0, epsrel=1e-9)[0]
            total += v if part == 0 else 1j * v
    # Beyond `top` the static kernel (1 - nu) / (mu eta) times the mean of sinc^2, 1 / (2 (eta b)^2).
    total += (1 - poisson) / (shear_modulus * (1 + 2j * damping)) / (4 * b**2 * top**2)
    return 2 / np.pi * total


def _psv_matrix(k, omega, mu, lam, rho):
    """First-order P-SV system d/dz [u_x, u_z, s_xz, s_zz] = A y for fields e^{i(omega t - k x)},
    z down, for an array of wavenumbers k (shape (n, 4, 4)).  The same matrix governs the
    axisymmetric vertical point load with radial wavenumber k (Kausel 2006, Fundamental
    Solutions in Elastodynamics)."""
    k = np.atleast_1d(np.asarray(k, dtype=complex))
    l2m = lam + 2 * mu
    a = np.zeros(k.shape + (4, 4), dtype=complex)
    a[:, 0, 1], a[:, 0, 2] = 1j * k, 1 / mu
    a[:, 1, 0], a[:, 1, 3] = 1j * k * lam / l2m, 1 / l2m
    a[:, 2, 0] = k * k * l2m - rho * omega**2 - k * k * lam**2 / l2m
    a[:, 2, 3] = 1j * k * lam / l2m
    a[:, 3, 1], a[:, 3, 2] = -rho * omega**2, 1j * k
    return a


def layered_surface_vertical(k, omega, layers, halfspace):
    """Vertical surface displacement (down) for a unit vertical surface load in the 2D
    horizontal wavenumber domain (|k|, an array), by the direct stiffness method: each
    layer's exact 4x4 stiffness from its propagator, the half-space's from its decaying
    waves, assembled and solved (Kausel and Roesset 1981, BSSA 71).  `layers` is a list of
    (thickness, shear modulus, Poisson ratio, density, damping), `halfspace` the same
    without thickness.
    """
    from scipy.linalg import expm

    k = np.atleast_1d(np.asarray(k, float))
    h0, g0, nu0, rho0, beta0 = layers[0]
    # Waves this short decay within the top layer (e^-20 at its base): its half-space.
    deep = k * h0 > 20
    if deep.any():
        out = np.empty(k.size, dtype=complex)
        out[deep] = halfspace_surface_vertical(k[deep], omega, g0, rho0, nu0, beta0)
        if (~deep).any():
            out[~deep] = layered_surface_vertical(k[~deep], omega, layers, halfspace)
        return out

    def lame(g, nu, beta):
        mu = g * (1 + 2j * beta)
        return mu, mu * 2 * nu / (1 - 2 * nu)

    # Thick layers are split so no sublayer nears a fixed-fixed resonance.
    pieces = []
    for h, g, nu, rho, beta in layers:
        cs = np.sqrt(g / rho)
        n = max(1, int(np.ceil(max(k.max() * h, omega * h / cs))))
        pieces += [(h / n, g, nu, rho, beta)] * n
    n_nodes = len(pieces) + 1
    kg = np.zeros((k.size, 2 * n_nodes, 2 * n_nodes), dtype=complex)
    for i, (h, g, nu, rho, beta) in enumerate(pieces):
        mu, lam = lame(g, nu, beta)
        p = expm(_psv_matrix(k, omega, mu, lam, rho) * h)
        p11, p12, p21, p22 = p[:, :2, :2], p[:, :2, 2:], p[:, 2:, :2], p[:, 2:, 2:]
        y = np.linalg.inv(p12)
        x = -y @ p11
        # Forces the nodes apply to the layer: -traction at the top, +traction at the bottom.
        kg[:, 2 * i:2 * i + 2, 2 * i:2 * i + 2] += -x
        kg[:, 2 * i:2 * i + 2, 2 * i + 2:2 * i + 4] += -y
        kg[:, 2 * i + 2:2 * i + 4, 2 * i:2 * i + 2] += p21 + p22 @ x
        kg[:, 2 * i + 2:2 * i + 4, 2 * i + 2:2 * i + 4] += p22 @ y
    g, nu, rho, beta = halfspace
    mu, lam = lame(g, nu, beta)
    ev, vec = np.linalg.eig(_psv_matrix(k, omega, mu, lam, rho))
    order = np.argsort(ev.real, axis=1)[:, :2]  # decaying with depth
    down = np.take_along_axis(vec, order[:, None, :], axis=2)
    kg[:, -2:, -2:] += -down[:, 2:] @ np.linalg.inv(down[:, :2])
    f = np.zeros((k.size, 2 * n_nodes, 1), dtype=complex)
    f[:, 1] = 1.0  # unit downward force on u_z at the surface
    return np.linalg.solve(kg, f)[:, 1, 0]


def layered_strip_compliance(xi, omega, layers, halfspace, half_width):
    """As halfspace_strip_compliance, for a layered half-space."""
    b = half_width
    cs_min = min(np.sqrt(g / rho) for _, g, _, rho, _ in layers)
    ks = omega / cs_min
    top = 150.0 / b + 4 * ks
    eta = np.unique(np.concatenate([np.linspace(0, 2 * ks + 1e-6, 1500), np.geomspace(2 * ks + 1e-3, top, 1500)]))
    vals = layered_surface_vertical(np.hypot(xi, eta), omega, layers, halfspace)
    integrand = vals * np.sinc(eta * b / np.pi) ** 2
    g0, nu0 = layers[0][1], layers[0][2]
    tail = (1 - nu0) / (g0 * (1 + 2j * layers[0][4])) / (4 * b**2 * top**2)
    return 2 / np.pi * (np.trapezoid(integrand, eta) + tail)


def newmark_rectangle_stress(pressure, y_range, x_range, z):
    """Vertical stress (compression positive) at depth z below the origin of a uniform
    pressure on the surface rectangle y_range x x_range of an elastic half-space: Newmark
    (1935), the Boussinesq integral for the corner of a rectangle, superposed with signs
    over the four rectangles the origin cuts."""

    def corner(a, b):
        m, n = a / z, b / z
        s = m * m + n * n + 1
        term = 2 * m * n * np.sqrt(s) / (m * m + n * n + m * m * n * n + 1) * (m * m + n * n + 2) / s
        return pressure / (4 * np.pi) * (term + np.arctan2(2 * m * n * np.sqrt(s), s - m * m * n * n))

    total = 0.0
    for ya, sy in ((y_range[1], 1), (y_range[0], -1)):
        for xa, sx in ((x_range[1], 1), (x_range[0], -1)):
            total += sy * sx * np.sign(ya) * np.sign(xa) * corner(abs(xa), abs(ya))
    return total
