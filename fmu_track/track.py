"""The discretely supported track in the frequency domain: the rail Green's function.

The rail is infinite.  Supports sit at x_m = m d for every integer m; each has its own
support chain, and all but finitely many are the baseline chain.  G(x_r, x_s; omega) is
found by an exact dynamic-stiffness model of the finite stretch of rail that holds every
source, receiver and non-baseline support, closed at both ends by the exact impedance of a
semi-infinite periodic track (its two decaying Floquet waves).  Nothing is truncated and
no wavenumber integral is approximated, so the answer is exact for the Euler-Bernoulli
rail at every frequency, the static one included.
"""
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import solve_banded

from .rail import Rail, element_stiffness, end_forces, subdivisions, transfer_matrix
from .support import SupportChain

# Nodes closer than this (m) are one node.
NODE_TOLERANCE = 1e-9
# |mu| of two Floquet waves this close to each other and to 1 means undamped propagation;
# the outgoing pair is then picked with a slightly damped frequency.
UNIT_CIRCLE_TOLERANCE = 1e-7


@dataclass(frozen=True)
class Track:
    """Rail on discrete supports at x_m = m * spacing, m any integer.

    `overrides` maps support indices to chains that differ from the baseline `support`
    (a hanging tie, a soft spot).
    """

    rail: Rail
    spacing: float
    support: SupportChain
    overrides: dict[int, SupportChain] = field(default_factory=dict)

    @property
    def periodic(self) -> bool:
        return not self.overrides

    def chain(self, m: int) -> SupportChain:
        return self.overrides.get(m, self.support)

    def track_modulus(self) -> float:
        """Static support stiffness per metre of rail (N/m^2) of the baseline supports."""
        return self.support.static_stiffness() / self.spacing


def floquet_waves(track: Track, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Propagation constants mu (|mu| < 1, per bay toward +x) and scaled state vectors of
    the two outgoing Floquet waves of the baseline periodic track.

    The cell is one bay of rail followed by the support at its right end; a wave
    satisfies s_{m+1} = mu s_m for the state just right of each support.
    Returns mu (n, 2) and vectors (n, 4, 2).
    """
    omega = np.atleast_1d(np.asarray(omega, dtype=float))
    mu, vec = _cell_eigen(track, omega)
    order = np.argsort(np.abs(mu), axis=1)
    mags = np.take_along_axis(np.abs(mu), order, axis=1)
    ambiguous = np.abs(mags[:, 2] - mags[:, 1]) < UNIT_CIRCLE_TOLERANCE
    if np.any(ambiguous):
        # Undamped pass band: the outgoing waves are those that decay once a little
        # loss is added; match them back to the lossless eigenvalues.
        mu_lossy, _ = _cell_eigen(track, omega[ambiguous], loss=1e-6)
        keep = np.argsort(np.abs(mu_lossy), axis=1)[:, :2]
        picked = np.take_along_axis(mu_lossy, keep, axis=1)
        for row, idx in enumerate(np.flatnonzero(ambiguous)):
            dist = np.abs(mu[idx][:, None] - picked[row][None, :])
            order[idx, :2] = np.argmin(dist, axis=0)
    sel = order[:, :2]
    mu_sel = np.take_along_axis(mu, sel, axis=1)
    vec_sel = np.take_along_axis(vec, sel[:, None, :], axis=2)
    return mu_sel, vec_sel


def _cell_eigen(track: Track, omega: np.ndarray, loss: float = 0.0):
    """Eigen-pairs of the scaled cell transfer matrix; `loss` adds a small causal loss
    (omega -> omega (1 - i loss) in the rail, K -> K (1 + i loss) in the support)."""
    a = track.spacing
    t_rail = transfer_matrix(track.rail, omega * (1 - 1j * loss), a, a)
    t_sup = np.broadcast_to(np.eye(4, dtype=complex), t_rail.shape).copy()
    # The support reaction -K u makes the shear jump: EI [u'''] = -K u.
    k_sup = track.support.stiffness(omega) * (1 + 1j * loss)
    t_sup[:, 3, 0] = -k_sup * a**3 / track.rail.complex_bending_stiffness(omega)
    return np.linalg.eig(t_sup @ t_rail)


def half_track_impedance(track: Track, omega: np.ndarray) -> np.ndarray:
    """Dynamic stiffness (n, 2, 2) on [u, u'] of the baseline track to the right of a node,
    the support at that node excluded: the forces the node applies to that half-track."""
    mu, vec = floquet_waves(track, omega)
    q, f = end_forces(track.rail, vec, track.spacing, omega)
    return f @ np.linalg.inv(q)


@dataclass(frozen=True)
class Stretch:
    """The explicitly modelled stretch of rail: node positions and which are supports."""

    x: np.ndarray
    on_support: np.ndarray  # bool per node
    support_index: np.ndarray  # support number m of each node on a support

    def find(self, positions: np.ndarray) -> np.ndarray:
        """Node index of each position (every position is a node)."""
        return np.searchsorted(self.x, positions - NODE_TOLERANCE)


def build_stretch(track: Track, positions: np.ndarray, omega_max: float) -> Stretch:
    d = track.spacing
    positions = np.asarray(positions, dtype=float)
    lo = int(np.floor(positions.min() / d)) - 1
    hi = int(np.ceil(positions.max() / d)) + 1
    if track.overrides:
        lo = min(lo, min(track.overrides) - 1)
        hi = max(hi, max(track.overrides) + 1)
    supports = np.arange(lo, hi + 1)
    x = np.concatenate([supports * d, positions])
    x = np.sort(x)
    x = x[np.concatenate([[True], np.diff(x) > NODE_TOLERANCE])]
    # Sub-divide each gap so no element nears its clamped-clamped pole.
    gaps = np.diff(x)
    counts = subdivisions(track.rail, omega_max, gaps)
    extra = [x[i] + gaps[i] * np.arange(1, n) / n for i, n in enumerate(counts) if n > 1]
    if extra:
        x = np.sort(np.concatenate([x] + extra))
    m = np.rint(x / d)
    on_support = np.abs(x - m * d) <= NODE_TOLERANCE
    x = np.where(on_support, m * d, x)
    return Stretch(x=x, on_support=on_support, support_index=m.astype(int))


def solve_stretch(track: Track, stretch: Stretch, omega: np.ndarray, source_nodes: np.ndarray) -> np.ndarray:
    """Nodal rail displacements (n_omega, n_nodes, n_sources) for unit downward forces."""
    omega = np.atleast_1d(np.asarray(omega, dtype=float))
    n_nodes = stretch.x.size
    n_dof = 2 * n_nodes
    nw = omega.size
    ab = np.zeros((nw, 7, n_dof), dtype=complex)

    def add_block(block, node_a, node_b):
        # block (nw, 2, 2) coupling node_a rows to node_b columns, banded storage.
        for r in range(2):
            for c in range(2):
                row, col = 2 * node_a + r, 2 * node_b + c
                ab[:, 3 + row - col, col] += block[:, r, c]

    lengths = np.diff(stretch.x)
    keys = np.round(lengths / NODE_TOLERANCE).astype(np.int64)
    for key in np.unique(keys):
        ke = element_stiffness(track.rail, omega, float(lengths[keys == key][0]))
        for e in np.flatnonzero(keys == key):
            for (ra, rb) in ((0, e), (1, e + 1)):
                for (ca, cb) in ((0, e), (1, e + 1)):
                    add_block(ke[:, 2 * ra:2 * ra + 2, 2 * ca:2 * ca + 2], rb, cb)
    chains: dict[int, np.ndarray] = {}
    for node in np.flatnonzero(stretch.on_support):
        chain = track.chain(int(stretch.support_index[node]))
        if id(chain) not in chains:
            chains[id(chain)] = chain.stiffness(omega)
        ab[:, 3, 2 * node] += chains[id(chain)]
    z_right = half_track_impedance(track, omega)
    mirror = np.diag([1.0, -1.0])
    add_block(mirror @ z_right @ mirror, 0, 0)
    add_block(z_right, n_nodes - 1, n_nodes - 1)
    rhs = np.zeros((n_dof, source_nodes.size), dtype=complex)
    rhs[2 * source_nodes, np.arange(source_nodes.size)] = 1.0
    out = np.empty((nw, n_nodes, source_nodes.size), dtype=complex)
    for i in range(nw):
        out[i] = solve_banded((3, 3), ab[i], rhs)[0::2]
    return out


def greens(track: Track, receivers, sources, omega) -> np.ndarray:
    """Rail Green's function G(x_r, x_s; omega) in m/N, shape (n_omega, n_r, n_s).

    The rail displacement at each receiver for a unit harmonic downward force at each
    source, time dependence e^{+i omega t}.

    >>> from fmu_track.support import SupportChain, RigidSubgrade
    >>> chain = SupportChain(1e8, 1e4, 150.0, 1e8, 5e4, 300.0, RigidSubgrade())
    >>> t = Track(Rail(2.1e11, 3.04e-5, 60.0), 0.6, chain)
    >>> greens(t, [0.0, 0.3], [0.3], [0.0, 600.0]).shape
    (2, 2, 1)
    """
    receivers = np.atleast_1d(np.asarray(receivers, dtype=float))
    sources = np.atleast_1d(np.asarray(sources, dtype=float))
    omega = np.atleast_1d(np.asarray(omega, dtype=float))
    stretch = build_stretch(track, np.concatenate([receivers, sources]), float(np.abs(omega).max()))
    g = solve_stretch(track, stretch, omega, stretch.find(sources))
    return g[:, stretch.find(receivers), :]


def receptance(track: Track, position: float, omega) -> np.ndarray:
    """Point receptance G(x, x; omega) of the rail (m/N), shape (n_omega,)."""
    return greens(track, [position], [position], omega)[:, 0, 0]


def support_responses(track: Track, supports, sources, omega) -> dict[str, np.ndarray]:
    """Per unit harmonic force at each source: rail, sleeper and ballast displacement (m/N)
    at the listed supports, the rail-seat force and the ballast-subgrade force (N/N).
    Each array has shape (n_omega, n_supports, n_sources)."""
    supports = np.atleast_1d(np.asarray(supports, dtype=int))
    omega = np.atleast_1d(np.asarray(omega, dtype=float))
    x_sup = supports * track.spacing
    g = greens(track, x_sup, sources, omega)
    out = {key: np.empty_like(g) for key in ("rail", "sleeper", "ballast", "rail_seat_force", "subgrade_force")}
    out["rail"] = g
    for j, m in enumerate(supports):
        ratios = track.chain(int(m)).responses(omega)
        for key, ratio in ratios.items():
            out[key][:, j, :] = ratio[:, None] * g[:, j, :]
    return out
