"""Element matrices of the 2.5D 4-node quadrilateral (dissertation eq. 3-20 to 3-25).

With d/dx -> -i xi the strain is B u = (B0 - i xi Bx) u, and the stiffness
integral of B^H C B splits as K(xi) = K0 + i xi K1 + xi^2 K2,

    K0 = int B0^T C B0,   K1 = int (Bx^T C B0 - B0^T C Bx),   K2 = int Bx^T C Bx,

K1 antisymmetric.  Degrees of freedom node by node: [u_x, u_y, u_z].
"""
import numpy as np

_GAUSS = np.array([-1.0, 1.0]) / np.sqrt(3.0)
_CORNERS = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=float)


def _shape(r: float, s: float):
    n = 0.25 * (1 + _CORNERS[:, 0] * r) * (1 + _CORNERS[:, 1] * s)
    dn = 0.25 * np.stack([_CORNERS[:, 0] * (1 + _CORNERS[:, 1] * s), _CORNERS[:, 1] * (1 + _CORNERS[:, 0] * r)])
    return n, dn


def _strain_operators(n: np.ndarray, dyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """B0 and Bx (6 x 12, Voigt order xx, yy, zz, yz, xz, xy) at one point from the shape
    functions `n` and their derivatives `dyz` (rows d/dy, d/dz)."""
    b0 = np.zeros((6, 12))
    bx = np.zeros((6, 12))
    for i in range(4):
        ux, uy, uz = 3 * i, 3 * i + 1, 3 * i + 2
        dy, dz = dyz[0, i], dyz[1, i]
        b0[1, uy] = dy
        b0[2, uz] = dz
        b0[3, uy], b0[3, uz] = dz, dy
        b0[4, ux] = dz
        b0[5, ux] = dy
        bx[0, ux] = n[i]
        bx[4, uz] = n[i]
        bx[5, uy] = n[i]
    return b0, bx


def centroid_strain_operators(coords: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """B0 and Bx at the element centre: the strain there is (B0 - i xi Bx) u_e for the
    element's nodal displacements u_e at wavenumber xi."""
    n, dn = _shape(0.0, 0.0)
    return _strain_operators(n, np.linalg.solve(dn @ coords, dn))


def quad_matrices(coords: np.ndarray, elasticity: np.ndarray, density: float):
    """K0, K1, K2 and the consistent mass M (each 12 x 12) of one element.

    `coords` are the four corners (y, z), counter-clockwise in (y, z).

    >>> from fmu_track.fem25d.material import Soil
    >>> c = Soil(1e8, 0.3, 2000.0, 0.0).elasticity()
    >>> k0, k1, k2, m = quad_matrices(np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]]), c, 2000.0)
    >>> bool(np.allclose(k1, -k1.T)), round(float(m.sum()) / 3, 6)
    (True, 2000.0)
    """
    k0 = np.zeros((12, 12), dtype=complex)
    k1 = np.zeros((12, 12), dtype=complex)
    k2 = np.zeros((12, 12), dtype=complex)
    m = np.zeros((12, 12))
    for r in _GAUSS:
        for s in _GAUSS:
            n, dn = _shape(r, s)
            jac = dn @ coords  # d(y, z)/d(r, s)
            det = np.linalg.det(jac)
            if det <= 0:
                raise ValueError(f"element with corners {coords.tolist()} is inverted or degenerate")
            dyz = np.linalg.solve(jac, dn)  # rows d/dy, d/dz
            b0, bx = _strain_operators(n, dyz)
            k0 += det * b0.T @ elasticity @ b0
            k1 += det * (bx.T @ elasticity @ b0 - b0.T @ elasticity @ bx)
            k2 += det * bx.T @ elasticity @ bx
            nn = np.zeros((3, 12))
            for i in range(4):
                nn[:, 3 * i:3 * i + 3] = np.eye(3) * n[i]
            m += det * density * nn.T @ nn
    return k0, k1, k2, m
