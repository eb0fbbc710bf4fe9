"""Fast frequency sweeps of the 2.5D model: an adaptive rational-Krylov reduced model per
wavenumber.

At a fixed wavenumber the dynamic stiffness is affine in omega^2, D = A(xi) - omega^2 M.
A few factorisations D(sigma_j) at shifts sigma_j, each reused for a block of moments
(D(sigma)^-1 M)^k D(sigma)^-1 f, span a basis V on which the system is projected.  Shifts
are chosen greedily where the residual of the reduced solution over a fine training grid
of frequencies is largest, which finds the sharp ridges (omega = c_R xi, one per guided
mode) that a uniform grid misses.  The residual norm costs a few r x r products per
frequency through precomputed Gram matrices.

The projection is two-sided without extra solves: D(xi)^T = D(-xi) = R D(xi) R, R
flipping u_x, and the footprint load f has R f = f, so the dual basis is R V and the
reduced matrices V^T R D V are complex symmetric, which matches twice the moments of the
output f^T u.
"""
from dataclasses import dataclass

import numpy as np
import scipy.linalg as la

from .model import Model, factorize


@dataclass(frozen=True)
class ReducedSweep:
    """Reduced model of the footprint compliance at one wavenumber, in pole-residue form:
    H(xi, omega) = sum_j residues_j / (poles_j - omega^2)."""

    xi: float
    shifts: tuple[float, ...]
    poles: np.ndarray  # in omega^2
    residues: np.ndarray
    max_residual: float  # largest relative residual ||D V y - f|| / ||f|| on the training grid

    @property
    def order(self) -> int:
        return self.poles.size

    def compliance(self, omega: np.ndarray, causal: bool = False) -> np.ndarray:
        """Footprint compliance H(xi, omega) for real omega >= 0 (any shape): of the
        section as assembled (hysteretic loss), or `causal`, its causal counterpart.

        Hysteretic loss (the same at every frequency, as soil damping ratios are given) has
        no causal impulse response: each mode r / (p - omega^2) = rho / (s - omega) +
        rho / (s + omega), p = s^2 with Im s > 0 and rho = r / (2 s), answers before the
        load through its second pole, -s, which lies in the lower half-plane.  The causal
        counterpart moves that pole to -conj(s), rho / (s - omega) + conj(rho) /
        (conj(s) + omega): for omega >= 0 the real part is unchanged, and the imaginary
        part is the one causality (Kramers-Kronig) requires of it.  Each mode keeps its
        resonance and its loss there, the loss now falls to zero at rest and grows above
        the resonance, as a viscous one does; in time, the hysteretic response's precursor
        is folded onto the response after the load, h(t) + h(-t) for t > 0.
        """
        w = np.asarray(omega, float)[..., None]
        if not causal:
            return (self.residues / (self.poles - w * w)).sum(axis=-1)
        s = np.sqrt(self.poles.astype(complex))
        s = np.where(s.imag < 0, -s, s)
        rho = self.residues / (2 * s)
        return (rho / (s - w) + rho.conj() / (s.conj() + w)).sum(axis=-1)


def pole_residue(a_r: np.ndarray, m_r: np.ndarray, b_r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Poles and residues of b^T (A - omega^2 M)^-1 b for complex symmetric A and M:
    eigenvectors normalised so phi^T M phi = 1 diagonalise both."""
    lam, phi = la.eig(a_r, m_r)
    norm = np.einsum("ij,ik,kj->j", phi, m_r, phi)
    return lam, (b_r @ phi) ** 2 / norm


def _flip(model: Model) -> np.ndarray:
    """The diagonal of R on the free dofs: -1 on u_x, +1 on u_y and u_z."""
    return np.where(model.free % 3 == 0, -1.0, 1.0)


class _Basis:
    """Orthonormal columns in one growing array, with A V and M V kept for every column and
    the projections of the residual estimate grown block by block as columns arrive: each
    shift then costs work in its new columns only."""

    def __init__(self, a, m, f: np.ndarray, flip: np.ndarray):
        self.a, self.m, self.f, self.flip = a, m, f, flip
        self.v = np.empty((f.size, 32), dtype=complex)
        self.count = 0
        self.done = 0  # columns already in the projections below
        self.av = self.mv = np.empty((f.size, 0), dtype=complex)
        self.blocks = {name: np.empty((0, 0), dtype=complex) for name in ("a_r", "m_r", "g_aa", "g_am", "g_mm")}

    def append(self, v: np.ndarray) -> np.ndarray | None:
        """Orthonormalise v against the basis (twice, classical Gram-Schmidt) and append it;
        returns the new unit vector, or None if v adds no new direction."""
        norm0 = np.linalg.norm(v)
        q = self.v[:, :self.count]
        for _ in range(2):
            v = v - q @ (v.conj() @ q).conj()  # q^H v without copying q
        norm = np.linalg.norm(v)
        if norm <= 1e-10 * norm0:
            return None
        if self.count == self.v.shape[1]:
            self.v = np.concatenate([self.v, np.empty_like(self.v)], axis=1)
        self.v[:, self.count] = v / norm
        self.count += 1
        return self.v[:, self.count - 1]

    def project(self) -> dict:
        """V^T R A V, V^T R M V, the Gram matrices (A V)^H (A V), (A V)^H (M V), (M V)^H (M V)
        and the products with f, for the columns so far."""
        old, k = self.done, self.count
        new = self.v[:, old:k]
        self.av = np.concatenate([self.av, self.a @ new], axis=1)
        self.mv = np.concatenate([self.mv, self.m @ new], axis=1)
        v, av, mv, flip = self.v[:, :k], self.av, self.mv, self.flip[:, None]
        pairs = {"a_r": (v, flip * av, False), "m_r": (v, flip * mv, False), "g_aa": (av, av, True),
                 "g_am": (av, mv, True), "g_mm": (mv, mv, True)}
        for name, (left, right, conj) in pairs.items():
            lt = left.conj().T if conj else left.T
            grown = np.empty((k, k), dtype=complex)
            grown[:old, :old] = self.blocks[name]
            grown[:, old:] = lt @ right[:, old:]
            grown[old:, :old] = lt[old:] @ right[:, :old]
            self.blocks[name] = grown
        self.done = k
        return dict(self.blocks, b_r=v.T @ self.f, h_a=av.conj().T @ self.f, h_m=mv.conj().T @ self.f)


def _quadratic(y: np.ndarray, g: np.ndarray) -> np.ndarray:
    """y_n^H g y_n for every column n of y."""
    return np.einsum("in,ij,jn->n", y.conj(), g, y)


def _moments(basis: "_Basis", lu, m, q, count: int):
    """Up to `count` further moments (D^-1 M)^k q at the shift of `lu`; returns the last
    vector added (q itself if none was)."""
    for _ in range(count):
        if q is None:
            break
        nxt = basis.append(lu.solve(m @ q))
        if nxt is None:
            break
        q = nxt
    return q


def reduce_wavenumber(model: Model, xi: float, omega_max: float, tol: float = 1e-3, moments: int = 10,
                      train: int = 400, max_shifts: int = 16, reuse: float = 0.25) -> ReducedSweep:
    """Build the reduced model of one wavenumber for 0 <= omega <= omega_max.

    The next enrichment goes where the relative residual ||D V y - f|| / ||f|| over
    `train` frequencies is largest: `moments` more moments at the factorised shift
    nearest to it if that lies within `reuse` * omega_max, else at a new shift there;
    enrichment stops once it changes the compliance nowhere on the grid by more than
    `tol` of its largest value.  (At Kingston's longest waves reuse cut the
    factorisations from 8 to 3, docs/benchmarks.md.)
    """
    a = (model.k0 + (1j * xi) * model.k1 + xi**2 * model.k2).tocsc()
    m = model.m
    f = model.load.astype(complex)
    flip = _flip(model)
    grid = np.linspace(0.0, omega_max, train)
    basis = _Basis(a, m, f, flip)
    shifts: list[float] = []
    sigma = 0.5 * omega_max
    norm_f = np.linalg.norm(f)
    previous = None
    factors: dict[float, tuple] = {}  # shift -> (its LU, the last moment solved there)
    while True:
        # Rational Arnoldi: each moment is solved from the orthonormalised previous one.
        # A factorisation costs about twenty solves, so next to a shift already factorised
        # its sequence of moments is continued instead.
        before = basis.count
        near = min(factors, key=lambda s: abs(s - sigma), default=None)
        if near is not None and abs(near - sigma) <= reuse * omega_max:
            lu, q = factors[near]
            q = _moments(basis, lu, m, q, moments)
        if basis.count == before:  # nothing near, or the sequence there is spent
            lu = factorize(a - sigma**2 * m)
            q = _moments(basis, lu, m, basis.append(lu.solve(f)), moments - 1)
            shifts.append(sigma)
            near = sigma
        factors[near] = (lu, q)
        p = basis.project()
        a_r, m_r, b_r = p["a_r"], p["m_r"], p["b_r"]
        g_aa, g_am, g_mm, h_a, h_m = p["g_aa"], p["g_am"], p["g_mm"], p["h_a"], p["h_m"]
        # All training frequencies at once through the eigenvectors of the reduced pencil.
        lam, phi = la.eig(a_r, m_r)
        phi = phi / np.sqrt(np.einsum("ij,ik,kj->j", phi, m_r, phi))
        w2 = grid**2
        y = phi @ ((phi.T @ b_r)[:, None] / (lam[:, None] - w2[None, :]))  # (r, n_train)
        h = b_r @ y
        r2 = (_quadratic(y, g_aa) - 2 * w2 * _quadratic(y, g_am).real + w2**2 * _quadratic(y, g_mm)
              - 2 * (h_a.conj() @ y).real + 2 * w2 * (h_m.conj() @ y).real + norm_f**2)
        res = np.sqrt(np.maximum(r2.real, 0.0)) / norm_f
        change = np.inf if previous is None else np.abs(h - previous).max() / np.abs(h).max()
        previous = h
        worst = int(np.argmax(res))
        if change < tol or len(shifts) >= max_shifts:
            poles, residues = pole_residue(a_r, m_r, b_r)
            sweep = ReducedSweep(xi, tuple(shifts), poles, residues, float(res[worst]))
            # The eigen route must agree with plain solves of the reduced system.
            probe = grid[:: max(1, grid.size // 16)]
            plain = np.array([b_r @ la.solve(a_r - w * w * m_r, b_r) for w in probe])
            gap = np.abs(sweep.compliance(probe) - plain).max() / np.abs(plain).max()
            if gap > 1e-7:
                raise ArithmeticError(f"pole-residue form of the reduced model at xi = {xi} is ill-conditioned ({gap:.1e})")
            return sweep
        sigma = float(grid[worst])
