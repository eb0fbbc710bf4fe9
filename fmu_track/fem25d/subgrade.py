"""The 2.5D subgrade as the ground under the track's supports (DESIGN 2.4).

The track needs the compliance of the track-subgrade interface,
H_s(xi, omega) = H_fem(xi, omega) sinc^2(xi w / 2), the vertical displacement averaged
over the sleeper footprint (length across the track from the 2.5D model, width w along
it) under a unit load on that footprint.  Three levels:

- local: each support rests on the footprint impedance of a single sleeper,
  1 / C(0, omega) with C(x, omega) = 1/(2 pi) int H_s e^{-i xi x} d xi;
- dissertation (pages 47-48 and 51 of Gao 2016): each support rests on the impedance
  of the footprint under a unit load moving at the train's speed v,
  1 / C_v(omega) with C_v(omega) = 1/(2 pi) int H_s(xi, omega + xi v) d xi, so that the
  ground softens as v nears its wave speeds (v = 0 is the local level).  A heuristic:
  a support does not move, but the ground is taken to answer it as it answers the
  moving load, at the frequency the support sees;
- coupled: supports interact through the soil.  Under a moving load every support
  quantity at frequency omega is a Bloch wave e^{-i xi_0 m d}, xi_0 = omega / v, so the
  soil under each support has the compliance (1/d) sum_k H_s(xi_0 + 2 pi k / d, omega)
  (Poisson's formula): exact for the periodic track, and where the speed enters.

The soil's damping ratios are hysteretic (a loss the same at every frequency, as
small-strain soil data give it), which answers before the load.  By default
(`causal`) the ground takes the causal counterpart of the section's compliance, mode by
mode of the reduced models (ReducedSweep.compliance): the real part of the compliance
kept, the imaginary part the one causality requires of it, so that the frequency-domain
studies and the time-domain kernels describe the same causal ground.
"""
import hashlib
import json
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from functools import cached_property
from pathlib import Path

import numpy as np

from .executors import executor_for
from .mesh import Block, Layer, MeshSpec, build_mesh
from .model import assemble
from .reduced import ReducedSweep
from .table import ComplianceTable, build_table, wavenumber_grid

CACHE_VERSION = 2  # 2: moments continued at nearby shifts (reduced.py)
# Bloch harmonics of the coupled level on each side; the terms fall off as k^-3.
HARMONICS = 12
# Hz: below this the hysteretic loss of the ground's impedance fades out (causality).
LOW_FREQUENCY = 0.5
# The coupled ground turns into the local one from this multiple of the table's highest
# frequency to the same multiple of its band: the moving-load solution puts a good part of
# a train's response near critical speed above the table (docs/site-format.md).
COUPLED_TOP = 2.0
# Wavenumbers (rad/m) for the footprint impedance integral of the local level.
_POINT_XI = np.geomspace(1e-3, 2e3, 700)


@dataclass(frozen=True)
class Fem25dSubgrade:
    layers: tuple[Layer, ...]
    blocks: tuple[Block, ...]
    spec: MeshSpec
    footprint_length: float  # m, across the track (the loaded width from y = 0)
    footprint_width: float  # m, along the track
    spacing: float  # m
    coupled: bool = True
    causal: bool = True  # the causal counterpart of the hysteretic loss (module docstring)
    # The dissertation's level, at the train's `speed` (m/s).  Left out of repr, which keys
    # the kernel caches: the other levels do not depend on them.
    dissertation: bool = field(default=False, repr=False)
    speed: float = field(default=0.0, repr=False)
    xi_min: float = 0.01
    xi_max: float = 10.0
    per_decade: int = 8
    tol: float = 1e-3
    cache_dir: str = "build/cache"
    rigid: bool = field(default=False, init=False)

    @property
    def level(self) -> str:
        return "coupled" if self.coupled else "dissertation" if self.dissertation else "local"

    def key(self) -> str:
        """Hash of every input that shapes the table."""
        shape = {k: v for k, v in asdict(self).items()
                 if k not in ("coupled", "causal", "dissertation", "speed", "cache_dir", "rigid", "spacing",
                              "footprint_width")}
        text = json.dumps([CACHE_VERSION, shape], sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:20]

    @cached_property
    def table(self) -> ComplianceTable:
        return load_or_build(self)

    def interface_compliance(self, xi, omega) -> np.ndarray:
        """H_s(xi, omega) (m/N per unit wavenumber density)."""
        xi = np.asarray(xi, float)
        return self.table(xi, omega, self.causal) * np.sinc(xi * self.footprint_width / (2 * np.pi)) ** 2

    def point_compliance(self, omega) -> np.ndarray:
        """C(0, omega) = (1/pi) int_0^inf H_s d xi: one sleeper's footprint (m/N)."""
        omega = np.atleast_1d(np.asarray(omega, float))[:, None]
        return _half_line(self.interface_compliance(_POINT_XI[None, :], omega)) / np.pi

    def moving_compliance(self, omega, speed: float) -> np.ndarray:
        """C_v(omega) = 1/(2 pi) int H_s(xi, omega + xi v) d xi: the footprint's compliance
        (m/N) under a unit load moving at v = `speed` (m/s) and oscillating at omega in its
        own frame (the dissertation's Green's function of the subgrade); v = 0 gives
        point_compliance.  H_s is even in xi: the two half-lines, xi v added and taken."""
        omega = np.atleast_1d(np.asarray(omega, float))[:, None]
        xi = _POINT_XI[None, :]
        return sum(_half_line(self.interface_compliance(xi, omega + sign * speed * xi)) for sign in (1.0, -1.0)) / (
            2 * np.pi)

    def at_speed(self, speed: float) -> "Fem25dSubgrade":
        """This ground as a train at `speed` (m/s) meets it: at the dissertation's level the
        impedance depends on the speed; the other levels are returned as they are."""
        if not self.dissertation or speed == self.speed:
            return self
        if not (np.isfinite(speed) and speed >= 0):
            raise ValueError(f"speed = {speed!r} m/s: must be a finite speed >= 0")
        moving = replace(self, speed=float(speed))
        moving.__dict__["table"] = self.table  # the same section: its table is shared, not reloaded
        return moving

    def bloch_compliance(self, omega, xi0) -> np.ndarray:
        """(1/d) sum_k H_s(xi0 + 2 pi k / d, omega): the soil under a support when all
        supports move as the Bloch wave e^{-i xi0 m d} (m/N)."""
        omega, xi0 = np.broadcast_arrays(np.asarray(omega, float), np.asarray(xi0, float))
        k = np.arange(-HARMONICS, HARMONICS + 1)
        xi = xi0[..., None] + 2 * np.pi * k / self.spacing
        return self.interface_compliance(xi, omega[..., None]).sum(axis=-1) / self.spacing

    def impedance(self, omega, xi=None) -> np.ndarray:
        """Dynamic stiffness (N/m) of the ground under one rail seat: coupled (Bloch
        wavenumber `xi`) when the level is coupled and `xi` is given, else local.

        The coupled ground is the table's (carried past its band by self-similarity) up to
        COUPLED_TOP times the table's highest frequency and the local one from
        COUPLED_TOP times its band on, blended in between: the time-domain kernels add the
        coupling below `coupled_band` only, and so describe the same ground as the
        moving-load solution."""
        omega = np.asarray(omega, float)
        local = self._footprint_impedance(omega, self._moving_table if self.dissertation else self._local_table)
        if not (self.coupled and xi is not None):
            return local
        omega, xi = np.broadcast_arrays(omega, np.asarray(xi, float))
        local = np.broadcast_to(local, omega.shape)
        blend = self._margin(np.abs(omega) / COUPLED_TOP)
        inside = blend < 1
        k = np.array(local, dtype=complex)
        coupled = self._fade_low_loss(1 / self.bloch_compliance(omega[inside], xi[inside]), omega[inside])
        k[inside] = (1 - blend[inside]) * coupled + blend[inside] * local[inside]
        return k

    @property
    def coupled_band(self) -> float:
        """Angular frequency (rad/s) from which the coupled ground is the local one."""
        return COUPLED_TOP * self.table.band

    def _margin(self, w: np.ndarray) -> np.ndarray:
        """0 up to the table's highest frequency, 1 from its band on, and a smoothstep
        between (value and slope continuous at both ends)."""
        top, band = self.table.omega_max, self.table.band
        s = np.clip((w - top) / (band - top), 0.0, 1.0)
        return s * s * (3 - 2 * s)

    def _footprint_impedance(self, omega: np.ndarray, footprint) -> np.ndarray:
        """The local (or the dissertation's) impedance from its compliance on a grid of
        frequencies, made fit for the time domain, so that it has an impulse response (the
        coupled one gets the first of these too):

        - with the section's hysteretic loss as it is (not `causal`), a loss that does not
          vanish at omega = 0, it is faded out below LOW_FREQUENCY as
          omega / sqrt(omega^2 + omega_c^2), which leaves the impedance smooth through 0
          (the causal loss vanishes at rest by itself);
        - above the highest frequency the mesh resolves the section is not known; there
          the ground is the spring and dashpot that match it at that frequency (a
          footprint radiates like a dashpot at high frequency), blended in smoothly
          over the table's margin.
        """
        w = np.abs(omega)
        grid, values = footprint
        top, band = self.table.omega_max, self.table.band
        table = 1 / (np.interp(np.minimum(w, band), grid, values.real)
                     + 1j * np.interp(np.minimum(w, band), grid, values.imag))
        edge = 1 / (np.interp(top, grid, values.real) + 1j * np.interp(top, grid, values.imag))
        dashpot = edge.real + 1j * w * edge.imag / top
        blend = self._margin(w)
        k = self._fade_low_loss((1 - blend) * table + blend * dashpot, w)
        return np.where(omega < 0, k.conj(), k)

    def _fade_low_loss(self, k: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """The hysteretic loss faded out below LOW_FREQUENCY, as omega / sqrt(omega^2 +
        omega_c^2): a loss that does not vanish at rest has no impulse response.  The
        causal ground's loss vanishes at rest already and is left as it is."""
        if self.causal:
            return k
        w = np.abs(omega)
        omega_c = 2 * np.pi * LOW_FREQUENCY
        return k.real + 1j * k.imag * w / np.sqrt(w * w + omega_c * omega_c)

    @cached_property
    def _local_table(self):
        grid = np.linspace(0.0, self.table.band, 513)
        return grid, self.point_compliance(grid)

    @cached_property
    def _moving_table(self):
        # Kept per section, footprint and speed: studies rebuild the track for every
        # change of pad or ballast, which does not change the ground.
        key = (self.key(), self.footprint_width, self.speed, self.causal)
        if key not in _MOVING:
            grid = np.linspace(0.0, self.table.band, 513)
            _MOVING[key] = grid, self.moving_compliance(grid, self.speed)
        return _MOVING[key]


_MOVING: dict = {}  # the dissertation level's compliances on their frequency grids


def _half_line(h: np.ndarray) -> np.ndarray:
    """int_0^inf h d xi for h sampled at _POINT_XI (last axis): the trapezoid over log xi,
    plus the flat start [0, xi_0]."""
    return np.trapezoid(h * _POINT_XI, np.log(_POINT_XI), axis=-1) + h[..., 0] * _POINT_XI[0]


def _cache_path(sub: Fem25dSubgrade) -> Path:
    return Path(sub.cache_dir) / f"subgrade-{sub.key()}.npz"


def _digest(arrays: dict) -> str:
    h = hashlib.sha256()
    for name in sorted(arrays):
        h.update(name.encode())
        h.update(np.ascontiguousarray(arrays[name]).tobytes())
    return h.hexdigest()


def save_table(table: ComplianceTable, path: Path, key: str) -> None:
    arrays = {"xi": table.xi, "omega_max": np.array(table.omega_max), "band": np.array(table.band)}
    for i, s in enumerate(table.sweeps):
        arrays[f"poles_{i}"] = s.poles
        arrays[f"residues_{i}"] = s.residues
        arrays[f"shifts_{i}"] = np.array(s.shifts)
        arrays[f"residual_{i}"] = np.array(s.max_residual)
    arrays["key"] = np.array(key)
    arrays["digest"] = np.array(_digest(arrays))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, **arrays)
    tmp.replace(path)


def load_table(path: Path, key: str) -> ComplianceTable:
    """Load a cached table; ValueError if it is stale (other inputs) or damaged."""
    try:
        with np.load(path) as data:
            arrays = {name: data[name] for name in data.files}
    except Exception as exc:  # a truncated or foreign file
        raise ValueError(f"{path}: unreadable cache ({exc})") from None
    stored_digest = str(arrays.pop("digest", ""))
    if str(arrays.get("key", "")) != key:
        raise ValueError(f"{path}: stale cache (made for other inputs)")
    if _digest(arrays) != stored_digest:
        raise ValueError(f"{path}: damaged cache (checksum mismatch)")
    sweeps = []
    for i, xi in enumerate(arrays["xi"]):
        sweeps.append(ReducedSweep(float(xi), tuple(arrays[f"shifts_{i}"].tolist()), arrays[f"poles_{i}"],
                                   arrays[f"residues_{i}"], float(arrays[f"residual_{i}"])))
    return ComplianceTable(tuple(sweeps), float(arrays["omega_max"]), float(arrays["band"]))


def compute_table(sub: Fem25dSubgrade, executor: str | None = None, log=sys.stderr) -> ComplianceTable:
    """Compute the table on local processes, or on the Dask scheduler named by `executor`."""
    start = time.perf_counter()
    mesh = build_mesh(list(sub.layers), sub.footprint_length, sub.spec, sub.blocks)
    model = assemble(mesh)
    xi = wavenumber_grid(sub.xi_min, sub.xi_max, sub.per_decade)
    print(f"2.5D subgrade: {len(mesh.elements)} elements, {model.size} unknowns, {xi.size} wavenumbers "
          f"{sub.xi_min:g}-{sub.xi_max:g} rad/m, 0-{sub.spec.max_frequency:g} Hz", file=log)
    pool = executor_for(model, executor)
    try:
        table = build_table(model, xi, 2 * np.pi * sub.spec.max_frequency, sub.tol, pool,
                            progress=lambda it, n: progress_bar(it, n, log))
    finally:
        pool.shutdown()
    print(f"2.5D subgrade: table computed in {time.perf_counter() - start:.1f} s", file=log)
    return table


def progress_bar(iterable, total, log, what="wavenumbers"):
    start = time.perf_counter()
    for i, item in enumerate(iterable, 1):
        log.write(f"\r  {what} [{'#' * int(30 * i / total):<30}] {i}/{total} {time.perf_counter() - start:6.1f} s")
        log.flush()
        yield item
    log.write("\n")


def load_or_build(sub: Fem25dSubgrade, executor: str | None = None, log=sys.stderr) -> ComplianceTable:
    path = _cache_path(sub)
    if path.exists():
        try:
            return load_table(path, sub.key())
        except ValueError as exc:
            print(f"{exc}; recomputing", file=log)
    table = compute_table(sub, executor, log)
    save_table(table, path, sub.key())
    return table
