"""Ground-surface response of the 2.5D section to a harmonic load at the track: the
transfer function a vibration engineer asks for.

u_z(x, y; omega) = 1/(2 pi) int U(xi, y; omega) e^{-i xi x} d xi = (1/pi) int_0^inf U cos(xi x) d xi
(U is even in xi), with U the 2.5D surface displacement for the interface load (unit force
under each rail of the symmetric pair, spread over the interface footprint).  Each
wavenumber is one direct sparse solve, which gives the whole surface at once; the
wavenumber grid is refined where the guided waves of the section propagate, between
omega / c_max and omega / c_min, where the integrand has its ridges.
"""
import numpy as np

from .mesh import build_mesh
from .executors import solver_map
from .model import assemble
from .section import solve_point
from .subgrade import Fem25dSubgrade


def wavenumbers_for(omega: float, speeds: list[float], footprint: float, points: int = 240) -> np.ndarray:
    """Wavenumber nodes (rad/m) for the inverse transform at one frequency."""
    c_min, c_max = min(speeds), max(speeds)
    top = max(3 * omega / c_min, 20 / footprint)
    coarse = np.linspace(0, top, points)
    ridge = np.linspace(0.8 * omega / c_max, 1.25 * omega / c_min, points) if omega > 0 else np.array([])
    return np.unique(np.concatenate([coarse, ridge]))


def surface_receptance(sub: Fem25dSubgrade, freqs_hz, receivers_y, x: float = 0.0, progress=lambda it: it,
                       executor: str | None = "local") -> np.ndarray:
    """Vertical ground-surface displacement (complex, m/N, downward) at lateral distances
    `receivers_y` (m from the centreline) and along-track offset `x` (m), per unit harmonic
    force under each rail, shape (n_freqs, n_receivers).  The solves run on `executor`
    (local processes by default, a Dask scheduler's address, or None: here)."""
    y = np.asarray(receivers_y, float)
    # Under the loaded footprint the response is the sleeper's near field, made of
    # wavenumbers far beyond what the mesh resolves; beside it they decay as e^{-xi (y - b)}.
    if np.any(y <= sub.footprint_length) or np.any(y > sub.spec.half_width):
        raise ValueError(f"receivers must lie beside the loaded footprint and within the modelled half-width "
                         f"({sub.footprint_length:g} to {sub.spec.half_width:g} m from the centreline), got {y.tolist()}")
    mesh = build_mesh(list(sub.layers), sub.footprint_length, sub.spec, sub.blocks)
    model = assemble(mesh)
    # The top of the section, left to right (the embankment crest and, beyond air, the
    # ground beside it): interpolate u_z in y over the exposed top surface.
    top = mesh.exposed_top()
    top = top[np.isin(3 * top + 2, model.free)]  # the fixed outer edge carries nothing
    top_y = mesh.nodes[top, 0]
    dof = np.searchsorted(model.free, 3 * top + 2)
    speeds = [s.shear_wave_speed for s in mesh.soils]
    out = np.empty((len(freqs_hz), y.size), dtype=complex)
    with solver_map(model, executor) as run:
        for i, f in enumerate(progress(list(freqs_hz))):
            w = 2 * np.pi * f
            xi = wavenumbers_for(w, speeds, sub.footprint_length)
            fields = run(solve_point, [(float(k), w) for k in xi])
            values = np.array([np.interp(y, top_y, u[dof].real) + 1j * np.interp(y, top_y, u[dof].imag) for u in fields])
            footprint = np.sinc(xi * sub.footprint_width / (2 * np.pi))
            out[i] = np.trapezoid(values * (footprint * np.cos(xi * x))[:, None], xi, axis=0) / np.pi
    return out

