"""Ground that couples the supports, in the fixed frame: the correction to the rail Green's
function of :mod:`fmu_track.track`, whose supports each stand on their own ground.

On the periodic track a point load at x_s splits into Bloch loads
sum_m delta(x - x_s - m d) e^{-i kappa m d}, kappa over the Brillouin zone (conventions in
:mod:`fmu_track.fourier`).  Under each, every support moves as U e^{-i kappa m d}, so the
coupled ground answers with the Bloch-summed impedance the moving-load solution uses
(support.stiffness(omega, kappa)), and the rail responds as

    u_kappa(x) = S(x - x_s) - K S(-x_s) S(x) / (1 + K S(0)),
    S(y) = (1/d) sum_n e^{-i xi_n y} / P(xi_n),   xi_n = kappa + 2 pi n / d,

with P the rail operator and K the support's dynamic stiffness.  G = (d / 2 pi) int u_kappa
d kappa.  The free-rail term is the same for local and coupled ground, so

    G_coupled - G_local = -(d / 2 pi) int (K_c - K_l) S(-x_s) S(x) / ((1 + K_c S0)(1 + K_l S0)) d kappa.

S is Bloch-periodic, S(m d + s) = e^{-i kappa m d} S(s), so one FFT over a uniform kappa grid
(spectrally accurate for the periodic integrand) gives every cell m at once.  The coupled
impedance turns into the local one above the 2.5D table (Fem25dSubgrade.impedance), so
the correction vanishes smoothly there and is computed below `coupled_band` only.
"""
import numpy as np

from .track import Track

# Bloch wavenumbers over the zone: resolves the soil's wave peaks at 5 % damping, and puts
# the aliased cells (beyond KAPPAS / 2) far beyond any kernel's reach.
KAPPAS = 2048
# Rail harmonics each side in S; the terms fall off as n^-4.
HARMONICS = 32


def coupling_band(track: Track) -> float:
    """The angular frequency (rad/s) below which the ground couples the supports; 0 if it
    does not."""
    sub = track.support.subgrade
    return float(sub.coupled_band) if getattr(sub, "coupled", False) else 0.0


def coupled_correction(track: Track, sources, receivers, omega) -> np.ndarray:
    """G_coupled - G_local (m/N), shape (len(sources), receivers.shape[1], len(omega)), for
    receivers (len(sources), n) at absolute positions (m); zero where the ground does not
    couple the supports or above the ground's coupled_band."""
    return coupled_corrections(track, sources, receivers, omega)[0]


def coupled_corrections(track: Track, sources, receivers, omega, supports=None, names=()) -> tuple:
    """coupled_correction's array, and for the supports numbered `supports` (len(sources),
    n; support m at x = m d) what the coupling adds to their responses beyond their local
    chain's ratio times the coupled rail displacement there: for each name of
    SupportChain.responses in `names` ("sleeper", "subgrade_force", ...) an array
    (len(sources), supports.shape[1], len(omega)), per newton at each source.  One pass
    over the frequencies serves both: the coupled impedances are the costly part.

    Under the Bloch load of kappa the rail at support m moves as e^{-i kappa m d} S(-x_s) /
    (1 + K_c S0) and the support follows with the coupled chain's ratio R_c(kappa); the
    tables take R_l times the rail, so the support's correction is

        (d / 2 pi) int (R_c - R_l) S(-x_s) e^{-i kappa m d} / (1 + K_c S0) d kappa.
    """
    sources = np.atleast_1d(np.asarray(sources, float))
    receivers = np.asarray(receivers, float).reshape(sources.size, -1)
    supports = np.zeros((sources.size, 0), int) if supports is None else np.asarray(supports, int)
    supports = supports.reshape(sources.size, -1)
    omega = np.atleast_1d(np.asarray(omega, float))
    rail = np.zeros((sources.size, receivers.shape[1], omega.size), dtype=complex)
    at_supports = {name: np.zeros((sources.size, supports.shape[1], omega.size), dtype=complex) for name in names}
    sub = track.support.subgrade
    if not getattr(sub, "coupled", False):
        return rail, at_supports
    d = track.spacing
    cell = np.floor(receivers / d)
    within = receivers - cell * d
    # The receivers' places in their cells, to 1e-9 m (grid kernels have a handful).
    places, where = np.unique(np.round(within, 9), return_inverse=True)
    where = where.reshape(receivers.shape)
    m = cell.astype(int) % KAPPAS
    m_supports = supports % KAPPAS
    rows = np.arange(sources.size)[:, None]
    kappa = 2 * np.pi * (np.arange(KAPPAS) + 0.5) / (KAPPAS * d)
    chain = track.support
    for k, w in enumerate(omega):
        if abs(w) >= sub.coupled_band:
            continue
        s0, lattice = _rail_lattice(track, w, kappa)
        at_sources = lattice(-sources).T  # (sources, kappa)
        local = chain.responses(np.array([w]))
        coupled = chain.responses(np.full(kappa.size, w), kappa)
        # The support's dynamic stiffness, local and coupled.
        k_local, k_coupled = local["rail_seat_force"][0], coupled["rail_seat_force"]
        weight = (k_coupled - k_local) / ((1 + k_coupled * s0) * (1 + k_local * s0))
        f = weight[None, None, :] * at_sources[:, None, :] * lattice(places).T[None, :, :]  # (src, place, kappa)
        rail[:, :, k] = -_over_cells(f)[rows, where, m]
        for name in names:
            f = ((coupled[name] - local[name][0]) / (1 + k_coupled * s0))[None, :] * at_sources
            at_supports[name][:, :, k] = _over_cells(f)[rows, m_supports]
    return rail, at_supports


def _rail_lattice(track: Track, omega: float, kappa: np.ndarray):
    """S(0) for each kappa, and the function y -> S(y) (kappa, len(y))."""
    rail, d = track.rail, track.spacing
    ei = rail.complex_bending_stiffness(np.array([omega]))[0]
    n = np.arange(-HARMONICS, HARMONICS + 1)
    xi = kappa[:, None] + 2 * np.pi * n[None, :] / d
    inv_p = 1 / (ei * xi**4 - rail.axial_force * xi**2 - rail.mass_per_length * omega**2)
    tail = 2 * (d / (2 * np.pi)) ** 4 / (3 * ei * (HARMONICS + 0.5) ** 3)
    s0 = (inv_p.sum(axis=1) + tail) / d

    def lattice(y):  # S(y) for each kappa (rows) and y (columns)
        return np.einsum("kn,knj->kj", inv_p, np.exp(-1j * xi[:, :, None] * y[None, None, :])) / d

    return s0, lattice


def _over_cells(f: np.ndarray) -> np.ndarray:
    """(d / 2 pi) int f e^{-i kappa m d} d kappa for every cell m (by FFT index) from f on
    the kappa grid (last axis): (1 / N) sum_j f_j e^{-i kappa_j m d}, kappa_j = 2 pi (j +
    1/2) / (N d)."""
    cells = np.fft.fftfreq(KAPPAS, 1.0 / KAPPAS)
    return np.fft.fft(f, axis=-1) / KAPPAS * np.exp(-1j * np.pi * cells / KAPPAS)
