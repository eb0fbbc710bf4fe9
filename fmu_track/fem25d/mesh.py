"""Structured quadrilateral meshes of the half cross-section, with absorbing layers.

The grid lines follow every layer interface and the edge of the sleeper footprint; the
element size obeys a wavelength rule per layer (at most `1 / elements_per_wavelength` of
the shear wavelength at the highest frequency) near the track and grows geometrically
toward the far field.  Beyond the domain, absorbing layers whose damping ratio grows
quadratically to `absorbing_damping` take the outgoing waves (Semblat et al. 2011,
"Seismic wave propagation in viscoelastic media with absorbing layers"), and the outer
edge is fixed.
"""
from dataclasses import dataclass

import numpy as np

from .material import Soil


@dataclass(frozen=True)
class Layer:
    """A horizontal layer from depth `top` to `bottom` (m, positive down) over the width."""

    top: float
    bottom: float
    soil: Soil


@dataclass(frozen=True)
class Block:
    """A polygonal region (y, z vertices, m) that replaces the layers where it lies;
    `soil=None` is air: its elements are removed (the space beside an embankment)."""

    vertices: tuple[tuple[float, float], ...]
    soil: Soil | None


@dataclass(frozen=True)
class MeshSpec:
    half_width: float = 80.0  # m, the dissertation's 160 m wide section
    depth: float = 20.0  # m
    max_frequency: float = 40.0  # Hz, for the wavelength rule
    # Bilinear elements are stiff: at 6 per shear wavelength a layered section is 27 % off
    # at max_frequency, at 10 per wavelength 9 %, at 14 5.5 % (tests/test_fem25d.py).
    elements_per_wavelength: float = 10.0
    fine_width: float = 10.0  # m from the centreline meshed at the finest size
    fine_depth: float | None = None  # m meshed at the finest size (default half the depth)
    growth: float = 1.1  # size ratio of neighbouring elements beyond fine_width
    max_size: float = 4.0  # m
    absorbing_thickness: float = 20.0  # m, beyond the sides and the bottom
    absorbing_damping: float = 0.6  # damping ratio at the outer edge of the layers


@dataclass(frozen=True)
class Mesh:
    nodes: np.ndarray  # (n, 2) y, z
    elements: np.ndarray  # (ne, 4) node indices, counter-clockwise in (y, z)
    soils: tuple[Soil, ...]
    element_soil: np.ndarray  # index into soils
    element_damping: np.ndarray  # damping ratio per element (material, raised in the layers)
    footprint: float  # m, loaded width from y = 0
    half_width: float
    depth: float

    def surface_nodes(self) -> np.ndarray:
        """Nodes on the top of the section (z = 0), ordered by y."""
        idx = np.flatnonzero(np.isclose(self.nodes[:, 1], 0.0))
        return idx[np.argsort(self.nodes[idx, 0])]

    def exposed_top(self) -> np.ndarray:
        """For each grid column, the highest node, ordered by y: the embankment crest and,
        beyond the air, the ground beside it."""
        y, z = self.nodes[:, 0], self.nodes[:, 1]
        order = np.lexsort((z, np.round(y, 9)))
        ys = np.round(y[order], 9)
        first = np.concatenate([[True], ys[1:] != ys[:-1]])
        nodes = order[first]
        return nodes[np.argsort(y[nodes])]


def graded(stops: list[float], sizes: list[float], fine_end: float, growth: float, max_size: float) -> np.ndarray:
    """Grid coordinates from stops[0] to stops[-1] with every stop a grid line.

    Between stops i and i+1 the element size is sizes[i] up to `fine_end`; beyond it each
    element is `growth` times the previous one, up to `max_size`.  The steps of each
    segment are scaled down together so the segment ends on its stop.
    """
    coords = [np.array([stops[0]])]
    h = sizes[0]
    for a, b, h0 in zip(stops[:-1], stops[1:], sizes):
        steps, x = [], a
        while x < b - 1e-9:
            h = h0 if x < fine_end else min(max_size, max(h0, h * growth))
            steps.append(h)
            x += h
        steps = np.array(steps) * (b - a) / sum(steps)
        coords.append(a + np.cumsum(steps))
    out = np.concatenate(coords)
    out[-1] = stops[-1]
    return out


def _inside(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Even-odd point-in-polygon test for many points."""
    y, z = points[:, 0], points[:, 1]
    inside = np.zeros(len(points), dtype=bool)
    n = len(polygon)
    for i in range(n):
        (y1, z1), (y2, z2) = polygon[i], polygon[(i + 1) % n]
        crosses = (z1 > z) != (z2 > z)
        with np.errstate(divide="ignore", invalid="ignore"):
            y_cross = y1 + (z - z1) * (y2 - y1) / (z2 - z1)
        inside ^= crosses & (y < y_cross)
    return inside


def build_mesh(layers: list[Layer], footprint: float, spec: MeshSpec = MeshSpec(), blocks: tuple[Block, ...] = ()) -> Mesh:
    """Mesh the half-section: layers stacked from z = 0 to `spec.depth` (the last one
    continues through the bottom absorbing layer), blocks over them, absorbing layers
    beside and below."""
    if abs(layers[0].top) > 1e-9 or abs(layers[-1].bottom - spec.depth) > 1e-9:
        raise ValueError(f"layers must run from z = 0 to the domain depth {spec.depth} m")
    for a, b in zip(layers[:-1], layers[1:]):
        if abs(a.bottom - b.top) > 1e-9:
            raise ValueError(f"layer gap or overlap at z = {a.bottom} m / {b.top} m")
    soils_all = [lay.soil for lay in layers] + [b.soil for b in blocks if b.soil is not None]
    h_rule = lambda soil: soil.shear_wave_speed / (spec.elements_per_wavelength * spec.max_frequency)
    # Lateral size: set by the softest soil anywhere near the surface.
    h_y = min(h_rule(s) for s in soils_all)
    y_stops = sorted({0.0, footprint, spec.half_width, spec.half_width + spec.absorbing_thickness})
    y_sizes = [min(h_y, footprint / 2)] + [h_y] * (len(y_stops) - 2)
    y = graded(y_stops, y_sizes, max(spec.fine_width, footprint), spec.growth, spec.max_size)
    z_stops = [lay.top for lay in layers] + [spec.depth, spec.depth + spec.absorbing_thickness]
    z_stops = sorted(set(z_stops))
    z_sizes = []
    for a in z_stops[:-1]:
        soil = next((lay.soil for lay in layers if lay.top <= a < lay.bottom), layers[-1].soil)
        block_soils = [b.soil for b in blocks if b.soil is not None]
        z_sizes.append(min([h_rule(soil)] + [h_rule(s) for s in block_soils if a < 2.0]))
    fine_depth = 0.5 * spec.depth if spec.fine_depth is None else spec.fine_depth
    z = graded(z_stops, z_sizes, fine_depth, spec.growth, spec.max_size)
    ny, nz = len(y), len(z)
    yy, zz = np.meshgrid(y, z, indexing="ij")
    nodes = np.column_stack([yy.ravel(), zz.ravel()])
    node_id = np.arange(ny * nz).reshape(ny, nz)
    # Counter-clockwise in (y, z): (i, j), (i+1, j), (i+1, j+1), (i, j+1).
    elems = np.stack([node_id[:-1, :-1], node_id[1:, :-1], node_id[1:, 1:], node_id[:-1, 1:]], axis=-1).reshape(-1, 4)
    centre = nodes[elems].mean(axis=1)
    soils: list[Soil] = []
    soil_index = np.full(len(elems), -1)

    def index_of(soil):
        if soil not in soils:
            soils.append(soil)
        return soils.index(soil)

    for lay in layers:
        sel = (centre[:, 1] >= lay.top) & ((centre[:, 1] < lay.bottom) | (lay is layers[-1]))
        soil_index[sel] = index_of(lay.soil)
    keep = np.ones(len(elems), dtype=bool)
    for block in blocks:
        sel = _inside(centre, np.array(block.vertices, dtype=float))
        if block.soil is None:
            keep &= ~sel
        else:
            soil_index[sel] = index_of(block.soil)
    damping = np.array([soils[i].damping_ratio for i in soil_index])
    # Absorbing layers: the damping ratio grows with the square of the depth into them.
    into = np.maximum((centre[:, 0] - spec.half_width), 0) / spec.absorbing_thickness
    into = np.maximum(into, np.maximum(centre[:, 1] - spec.depth, 0) / spec.absorbing_thickness)
    damping = damping + (spec.absorbing_damping - damping) * np.clip(into, 0, 1) ** 2
    elems, soil_index, damping = elems[keep], soil_index[keep], damping[keep]
    used = np.unique(elems)
    renumber = np.full(len(nodes), -1)
    renumber[used] = np.arange(len(used))
    return Mesh(nodes[used], renumber[elems], tuple(soils), soil_index, damping, footprint,
                spec.half_width, spec.depth)
