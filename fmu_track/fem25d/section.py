"""The whole cross-section's response at one (xi, omega): nodal displacements and the
stresses at element centres, for studies of the ground around the track."""
from dataclasses import dataclass

import numpy as np

from .element import centroid_strain_operators
from .executors import worker_model
from .mesh import Mesh
from .model import Model


@dataclass(frozen=True)
class Section:
    """The assembled model with the per-element operators that turn nodal displacements
    into stresses: sigma = C (B0 - i xi Bx) u_e (Voigt order xx, yy, zz, yz, xz, xy;
    tension positive, as in mechanics)."""

    model: Model
    b0: np.ndarray  # (n_elements, 6, 12)
    bx: np.ndarray  # (n_elements, 6, 12)
    elasticity: np.ndarray  # (n_elements, 6, 6), complex (hysteretic damping)
    dofs: np.ndarray  # (n_elements, 12) global dof numbers

    @property
    def mesh(self) -> Mesh:
        return self.model.mesh

    @classmethod
    def of(cls, model: Model) -> "Section":
        mesh = model.mesh
        b0, bx, c = [], [], []
        for e, conn in enumerate(mesh.elements):
            b0_e, bx_e = centroid_strain_operators(mesh.nodes[conn])
            b0.append(b0_e)
            bx.append(bx_e)
            c.append(mesh.soils[mesh.element_soil[e]].elasticity(float(mesh.element_damping[e])))
        dofs = (3 * mesh.elements[:, :, None] + np.arange(3)[None, None, :]).reshape(-1, 12)
        return cls(model, np.array(b0), np.array(bx), np.array(c), dofs)

    def nodal(self, u_free: np.ndarray) -> np.ndarray:
        """Full dof vector (fixed dofs zero) from free-dof values; last axis dofs."""
        u = np.zeros(u_free.shape[:-1] + (3 * len(self.mesh.nodes),), dtype=complex)
        u[..., self.model.free] = u_free
        return u

    def stress(self, u_full: np.ndarray, xi: float) -> np.ndarray:
        """Stresses (n_elements, 6) at the element centres for the full dof vector
        `u_full` of a field e^{-i xi x}."""
        ue = u_full[self.dofs]  # (n_elements, 12)
        strain = np.einsum("eij,ej->ei", self.b0 - 1j * xi * self.bx, ue)
        return np.einsum("eij,ej->ei", self.elasticity, strain)


def solve_point(args) -> np.ndarray:
    """Free-dof displacements for the footprint load at one (xi, omega); runs where the
    worker's model is set (fmu_track.fem25d.executors)."""
    xi, omega = args
    return worker_model().solve(xi, omega)
