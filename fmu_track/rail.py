"""The Euler-Bernoulli rail with axial force: exact transfer and dynamic-stiffness matrices.

The rail obeys EI u'''' + N u'' + m u_tt = f (u and f positive downward, N compression
positive).  Between loads the harmonic solution is carried exactly by the state vector
s = [u, u', u'', u'''] with s' = A s, so a length L of rail has the transfer matrix
expm(A L).  The matrix exponential stays finite and well conditioned at every frequency,
the static case and the degenerate roots included, which is why it is used rather than a
sum of exponentials.
"""
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

# The first clamped-clamped root of an Euler-Bernoulli element is lambda L = 4.730; the
# element dynamic stiffness has a pole there, so elements are kept well below it.
MAX_ELEMENT_LAMBDA_L = 3.0
# The frequency (Hz) at which a rail's loss factor is stated.
LOSS_FREQUENCY = 1000.0


@dataclass(frozen=True)
class Rail:
    """One rail. SI units: Pa, m^4, kg/m, N (compression positive).

    `loss_factor` is the rail's bending loss factor eta at LOSS_FREQUENCY (1 kHz), as
    stiffness-proportional damping, EI (1 + i eta omega / omega_ref).  Without it the
    periodic track rings for ever at the pinned-pinned band edge, where the rail vibrates
    between sleepers that hardly move and the pads cannot damp it.  A constant (hysteretic)
    loss factor is not used: it is not causal, and its impulse response has a slow tail
    that no time-domain kernel could hold.
    """

    youngs_modulus: float
    second_moment: float
    mass_per_length: float
    axial_force: float = 0.0
    loss_factor: float = 0.0

    @property
    def bending_stiffness(self) -> float:
        return self.youngs_modulus * self.second_moment

    def complex_bending_stiffness(self, omega) -> np.ndarray:
        """EI (1 + i eta omega / omega_ref) at each frequency (N m^2), omega_ref = 2 pi x 1 kHz."""
        return self.bending_stiffness * (1 + 1j * self.loss_factor * np.asarray(omega) / (2 * np.pi * LOSS_FREQUENCY))

    def free_wavenumber(self, omega: np.ndarray) -> np.ndarray:
        """Bending wavenumber of the free rail, (m omega^2 / EI)^(1/4), in rad/m."""
        return (self.mass_per_length * np.asarray(omega, float) ** 2 / self.bending_stiffness) ** 0.25

    def pinned_pinned_frequency(self, span: float) -> float:
        """First pinned-pinned frequency (Hz) of a span: (pi / (2 span^2)) sqrt(EI / m)."""
        return np.pi / (2 * span**2) * np.sqrt(self.bending_stiffness / self.mass_per_length)


def scaled_state_matrix(rail: Rail, omega: np.ndarray, scale: float) -> np.ndarray:
    """State matrix for the scaled state [u, a u', a^2 u'', a^3 u'''] per unit of x / a.

    Scaling by a length a of the order of the sleeper spacing keeps the four state
    components of one size, which the eigen-analysis of the periodic cell needs.
    Returns shape (len(omega), 4, 4).
    """
    omega = np.atleast_1d(np.asarray(omega, dtype=complex))
    ei = rail.complex_bending_stiffness(omega)
    a = np.zeros(omega.shape + (4, 4), dtype=complex)
    a[:, 0, 1] = a[:, 1, 2] = a[:, 2, 3] = 1.0
    a[:, 3, 0] = rail.mass_per_length * omega**2 * scale**4 / ei
    a[:, 3, 2] = -rail.axial_force * scale**2 / ei
    return a


def transfer_matrix(rail: Rail, omega: np.ndarray, length: float, scale: float) -> np.ndarray:
    """Scaled transfer matrix expm(A length) of a rail length, shape (n_omega, 4, 4)."""
    return expm(scaled_state_matrix(rail, omega, scale) * (length / scale))


def end_forces(rail: Rail, state: np.ndarray, scale: float, omega) -> tuple[np.ndarray, np.ndarray]:
    """Split a scaled state at the left end of a rail piece into nodal displacement
    q = [u, u'] and the nodal force the piece exerts back, f = [EI u''' + N u', -EI u''].

    These are the work-conjugate end forces of the weak form
    integral(EI u'' v'' - N u' v' - m omega^2 u v), so assembled element matrices are
    symmetric.  `state` has shape (n_omega, 4, k).
    """
    ei, n = rail.complex_bending_stiffness(np.atleast_1d(omega))[:, None], rail.axial_force
    u, s1, s2, s3 = state[..., 0, :], state[..., 1, :], state[..., 2, :], state[..., 3, :]
    q = np.stack([u, s1 / scale], axis=-2)
    f = np.stack([ei * s3 / scale**3 + n * s1 / scale, -ei * s2 / scale**2], axis=-2)
    return q, f


def element_stiffness(rail: Rail, omega: np.ndarray, length: float) -> np.ndarray:
    """Exact dynamic stiffness of a rail element, shape (n_omega, 4, 4).

    Degrees of freedom [u_0, u'_0, u_L, u'_L]; the matrix maps them to the forces and
    moments the nodes apply to the element.  Valid while lambda L stays below the first
    clamped-clamped root (see MAX_ELEMENT_LAMBDA_L).

    >>> r = Rail(2.1e11, 3.04e-5, 60.0)
    >>> k = element_stiffness(r, [0.0], 0.5)[0].real
    >>> bool(np.allclose(k[0], r.bending_stiffness / 0.5**3 * np.array([12, 6 * 0.5, -12, 6 * 0.5])))
    True
    """
    omega = np.atleast_1d(np.asarray(omega, dtype=complex))
    scale = length
    t = transfer_matrix(rail, omega, length, scale)
    # Columns of the left state: unit q0 (p0 free) and unit p0 give s(L) = T s(0).
    t11, t12 = t[:, :2, :2], t[:, :2, 2:]
    t21, t22 = t[:, 2:, :2], t[:, 2:, 2:]
    t12_inv = np.linalg.inv(t12)
    # Scaled p0 = X0 q0s + Y0 qLs, pL = XL q0s + YL qLs (all in scaled components).
    x0, y0 = -t12_inv @ t11, t12_inv
    xl, yl = t21 - t22 @ t12_inv @ t11, t22 @ t12_inv
    ei, n = rail.complex_bending_stiffness(omega), rail.axial_force
    # Scaled q_s = diag(1, a) q; forces from scaled p (second and third derivatives) and q_s.
    dq_inv = np.diag([1.0, scale])
    fp = np.zeros((omega.size, 2, 2), dtype=complex)  # f from scaled p
    fp[:, 0, 1] = ei / scale**3
    fp[:, 1, 0] = -ei / scale**2
    fq = np.array([[0.0, n / scale], [0.0, 0.0]])  # f from scaled q (axial part)
    k = np.empty((omega.size, 4, 4), dtype=complex)
    k[:, :2, :2] = (fq + fp @ x0) @ dq_inv
    k[:, :2, 2:] = (fp @ y0) @ dq_inv
    k[:, 2:, :2] = -(fp @ xl) @ dq_inv
    k[:, 2:, 2:] = -(fq + fp @ yl) @ dq_inv
    return k


def subdivisions(rail: Rail, omega_max: float, length) -> np.ndarray:
    """Number of equal elements each rail length needs so each element stays below the
    pole."""
    lam = float(rail.free_wavenumber(abs(omega_max)))
    return np.maximum(1, np.ceil(lam * np.asarray(length, float) / MAX_ELEMENT_LAMBDA_L)).astype(int)
