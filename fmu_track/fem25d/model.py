"""Sparse assembly of the 2.5D model and its solution at (xi, omega).

D(xi, omega) = K0 + i xi K1 + xi^2 K2 - omega^2 M on the free degrees of freedom, with
u_y = 0 on the symmetry plane y = 0 and the outer edge of the absorbing layers fixed.
"""
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from .element import quad_matrices
from .mesh import Mesh


def factorize(matrix: sp.spmatrix):
    """Sparse LU of a dynamic stiffness.  Its pattern is symmetric, so the minimum-degree
    ordering of A^T + A fills less than SuperLU's default column ordering: on Kingston
    site 1 a third less fill and 1.6 times faster (docs/benchmarks.md)."""
    return splu(sp.csc_matrix(matrix), permc_spec="MMD_AT_PLUS_A")


@dataclass(frozen=True)
class Model:
    mesh: Mesh
    k0: sp.csc_matrix
    k1: sp.csc_matrix
    k2: sp.csc_matrix
    m: sp.csc_matrix
    free: np.ndarray  # global dof numbers of the free dofs
    load: np.ndarray  # unit vertical load on the footprint, on the free dofs

    @property
    def size(self) -> int:
        return self.free.size

    def dynamic_stiffness(self, xi: float, omega: float) -> sp.csc_matrix:
        return (self.k0 + (1j * xi) * self.k1 + xi**2 * self.k2 - omega**2 * self.m).tocsc()

    def solve(self, xi: float, omega: float, rhs: np.ndarray | None = None) -> np.ndarray:
        """Free-dof displacements for the footprint load (or `rhs`) at one (xi, omega),
        omega >= 0."""
        if omega < 0:
            raise ValueError("solve at omega >= 0; negative frequencies follow by conjugation")
        b = self.load if rhs is None else rhs
        return factorize(self.dynamic_stiffness(xi, omega)).solve(b.astype(complex))

    def footprint_compliance(self, xi: float, omega: float) -> complex:
        """Vertical displacement averaged over the footprint (weighted as the load) for a
        unit vertical force spread uniformly over it, per unit of the x-wavenumber density."""
        return complex(self.load @ self.solve(xi, omega))

    def full_field(self, u_free: np.ndarray) -> np.ndarray:
        """Nodal displacements (n_nodes, 3) [u_x, u_y, u_z] from free-dof values."""
        u = np.zeros(3 * len(self.mesh.nodes), dtype=complex)
        u[self.free] = u_free
        return u.reshape(-1, 3)


def assemble(mesh: Mesh) -> Model:
    """Assemble K0, K1, K2 and M; identical rectangles share their element matrices."""
    n_dof = 3 * len(mesh.nodes)
    rows, cols = [], []
    vals = {"k0": [], "k1": [], "k2": [], "m": []}
    cache: dict[tuple, tuple] = {}
    for e, conn in enumerate(mesh.elements):
        xy = mesh.nodes[conn]
        soil = mesh.soils[mesh.element_soil[e]]
        beta = float(mesh.element_damping[e])
        key = (tuple(np.round((xy - xy[0]).ravel(), 9)), mesh.element_soil[e], round(beta, 9))
        if key not in cache:
            cache[key] = quad_matrices(xy, soil.elasticity(beta), soil.density)
        dofs = (3 * conn[:, None] + np.arange(3)[None, :]).ravel()
        rows.append(np.repeat(dofs, 12))
        cols.append(np.tile(dofs, 12))
        for name, mat in zip(("k0", "k1", "k2", "m"), cache[key]):
            vals[name].append(mat.ravel())
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    mats = {name: sp.coo_matrix((np.concatenate(v), (rows, cols)), shape=(n_dof, n_dof)).tocsc() for name, v in vals.items()}
    y, z = mesh.nodes[:, 0], mesh.nodes[:, 1]
    fixed = np.zeros(n_dof, dtype=bool)
    fixed[3 * np.flatnonzero(np.isclose(y, 0.0)) + 1] = True  # symmetry: u_y = 0
    outer = np.isclose(y, y.max()) | np.isclose(z, z.max())
    for c in range(3):
        fixed[3 * np.flatnonzero(outer) + c] = True
    free = np.flatnonzero(~fixed)
    load = _footprint_load(mesh)[free]
    sub = lambda a: a[free][:, free].tocsc()
    return Model(mesh, sub(mats["k0"]), sub(mats["k1"]), sub(mats["k2"]), sub(mats["m"]), free, load)


def _footprint_load(mesh: Mesh) -> np.ndarray:
    """Consistent nodal forces of a unit vertical force spread uniformly over the surface
    from y = 0 to y = footprint."""
    f = np.zeros(3 * len(mesh.nodes))
    surf = mesh.surface_nodes()
    ys = mesh.nodes[surf, 0]
    q = 1.0 / mesh.footprint
    for a, b, ya, yb in zip(surf[:-1], surf[1:], ys[:-1], ys[1:]):
        lo, hi = ya, min(yb, mesh.footprint)
        if hi <= lo:
            break
        h = yb - ya
        # Linear shape functions integrated over the loaded part [lo, hi] of the edge.
        fa = q * ((hi - lo) - ((hi - ya) ** 2 - (lo - ya) ** 2) / (2 * h))
        fb = q * ((hi - ya) ** 2 - (lo - ya) ** 2) / (2 * h)
        f[3 * a + 2] += fa
        f[3 * b + 2] += fb
    return f
