"""Time integration of the 10-DOF vehicle for co-simulation with a flexible track (DESIGN
sections 2.5 to 2.7 and 4), and the linearised frequency-domain answer it must reproduce.

The one-rail model.  The track carries ONE rail; each wheelset is loaded symmetrically by
its two wheels, so a force P_i of wheel i on the modelled rail is a force 2 P_i on wheelset
i.  Everything exchanged with the track is PER WHEEL on the modelled rail: forces in N,
compression positive (they push the rail down and the wheel up), displacements in m,
positive downward (sign conventions in :mod:`vehicle_models.vehicle` and
:mod:`vehicle_models.contact`).  The irregularity r(x) is the same on both rails.

The coupling contract, one step from t_n to t_{n+1} = t_n + dt:

* the track holds the wheel force F^n constant over [t_n, t_{n+1}) (zero-order hold);
* before the step the vehicle receives ``rail_free``: the rail displacement under each wheel
  at t_{n+1} caused by the forces of earlier steps; the force of this step adds the track's
  instantaneous compliance, ``u(t_{n+1}) = rail_free + compliance @ F^n`` (compliance a
  scalar c0 in m/N, the same wheel only, or a 4 x 4 matrix);
* the contact force at each step end is P^{n+1} = c_H (delta^{n+1})^1.5 with
  delta^{n+1} = z_w^{n+1} - u(t_{n+1}) - r(x(t_{n+1})), and the held force is the step
  average F^n = (P^n + P^{n+1}) / 2: the trapezoidal impulse dt F^n that the Newmark
  vehicle receives is then exactly the impulse the track receives.

The vehicle is integrated by Newmark's average-acceleration rule (trapezoidal, beta = 1/4,
gamma = 1/2), unconditionally stable and without numerical damping.  z_w^{n+1} is linear in
P^{n+1} through the Newmark effective stiffness, so each step is four nonlinear equations
in the four compressions, solved by Newton (:func:`solve_contact`).

Longitudinal motion is prescribed (:class:`Motion`); wheel i sits at
x_c(t) + vehicle.wheelset_offsets()[i], wheelset 1 leading in +x.

>>> from vehicle_models.vehicle import load_vehicle
>>> dyn = VehicleDynamics(load_vehicle("regional-coach"), dt=1e-4, motion=Motion(0.0, 50.0))
>>> F = dyn.step(np.zeros(4))            # rigid rail, smooth: the vehicle stays at rest
>>> bool(np.allclose(F, dyn.static_wheel_forces, rtol=1e-12)), round(dyn.time, 12)
(True, 0.0001)
"""
import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from scipy.linalg.lapack import dgesv

from .contact import DEFAULT_C_H, hertz_force, hertz_stiffness, static_compression
from .compiled import PARAMETER_SIZE, PARAMETERS, STATE, STATE_SIZE, bind, newton, travel_into
from .irregularity import Irregularity, RailIrregularity
from .vehicle import (BODY, WHEELSETS, Vehicle, VehicleError, gravity_loads, matrices,
                      static_wheel_forces, wheel_receptance)

# Contact forces are converged to this fraction of the mean static wheel force (or to the
# rounding level of the step's data, if that is coarser).
FORCE_TOLERANCE = 1e-12
NEWTON_ITERATIONS = 50
# try_step writes no outputs.
_NO_OUTPUTS, _NO_SLOTS = np.zeros(0), np.zeros(0, dtype=np.int64)
# Nonlinear Gauss-Seidel sweeps of the fallback solver.
FALLBACK_SWEEPS = 500
_EPS = np.finfo(float).eps
N_WHEELS = 4


@dataclass(frozen=True)
class Motion:
    """Prescribed longitudinal motion of the car-body centre: x_c(t) = x0 + speed t +
    acceleration t^2 / 2 (m), t the simulation time (s; x0 is the position at t = 0, not
    at the start time of a run).  The train does not reverse: a time at which the speed
    would be negative is refused.

    >>> m = Motion(100.0, 30.0, -2.0)
    >>> m.position(5.0), m.speed_at(5.0)
    (225.0, 20.0)
    >>> m.position(20.0)
    Traceback (most recent call last):
    ...
    vehicle_models.vehicle.VehicleError: Motion: speed -10 m/s at t = 20 s: the train does not reverse (it stops at t = 15 s)
    """

    x0: float
    speed: float
    acceleration: float = 0.0

    def __post_init__(self):
        for name in ("x0", "speed", "acceleration"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                unit = {"x0": "m", "speed": "m/s", "acceleration": "m/s^2"}[name]
                raise VehicleError(f"Motion: {name} = {value!r}: must be a finite number ({unit})")

    def speed_at(self, t: float) -> float:
        """Speed (m/s, >= 0) at time t (s)."""
        return self._speed(_time(t))

    def position(self, t: float) -> float:
        """Car-body centre position x_c(t) (m)."""
        t = _time(t)
        self._speed(t)
        return self.x0 + self.speed * t + 0.5 * self.acceleration * t * t

    def _speed(self, t: float) -> float:
        v = self.speed + self.acceleration * t
        # Rounding at the stopping time leaves -1e-16 m/s: that is a stop, not a reversal.
        if v < -1e-12 * (abs(self.speed) + abs(self.acceleration * t)):
            stop = f" (it stops at t = {-self.speed / self.acceleration:g} s)" if self.acceleration else ""
            raise VehicleError(f"Motion: speed {v:g} m/s at t = {t:g} s: the train does not reverse{stop}")
        return max(v, 0.0)


def _time(t) -> float:
    if isinstance(t, bool) or not isinstance(t, (int, float, np.floating, np.integer)) or not math.isfinite(t):
        raise VehicleError(f"Motion: t = {t!r}: must be a finite time (s)")
    return float(t)


class ContactNotConverged(VehicleError):
    """The contact equations of a step could not be solved."""


def solve_contact(a, coupling, c_h: float = DEFAULT_C_H, force_scale: float = 1e5, start=None,
                  newton_iterations: int | None = None, compiled: bool | None = None):
    """Solve the contact of one step: the compressions delta (m) and forces P (N) with

        delta = a - coupling @ P,    P = hertz_force(delta, c_h)   (P = 0 where delta <= 0),

    for `a` (n,) the compressions if all contact forces were zero and `coupling` (n, n) the
    compression lost per newton of contact force (m/N).  Returns (delta, P).

    The unknowns are the compressions, not the forces: the residual
    R(delta) = delta + coupling @ hertz_force(delta) - a has the Jacobian
    I + coupling diag(dP/d delta), which stays regular where a wheel leaves the rail
    (dP/d delta = 0 there), where a Newton iteration on the forces would meet a zero
    derivative.  For one wheel R is increasing and convex, so Newton converges from any
    start; coupled wheels get a backtracking line search, and if Newton still fails, a
    nonlinear Gauss-Seidel sweep whose one-wheel equations are each solved by that
    monotone Newton.  Converged when a full Newton correction moves the forces by less
    than FORCE_TOLERANCE x force_scale (N) and the compressions by less than that force
    over the Hertz stiffness at force_scale, or by the rounding level of the data if that
    is coarser.  Raises ContactNotConverged (a VehicleError) otherwise.  The Newton loop
    runs compiled (vehicle_models.compiled) when numba is installed, unless
    `compiled` is False.

    >>> d, P = solve_contact(np.array([1e-4, -1e-5]), 1e-11 * np.eye(2), 1e11)
    >>> bool(np.isclose(d[0] + 1e-11 * P[0], 1e-4, rtol=1e-14, atol=0)), float(P[1]), float(d[1])
    (True, 0.0, -1e-05)
    """
    a = np.asarray(a, dtype=float)
    coupling = np.asarray(coupling, dtype=float)
    stiffness = float(hertz_stiffness(force_scale, c_h))
    base_force = FORCE_TOLERANCE * force_scale
    size_a = np.abs(a).max()
    delta = a - coupling @ np.asarray(start, dtype=float) if start is not None else a.copy()
    iterations = NEWTON_ITERATIONS if newton_iterations is None else newton_iterations
    if compiled and newton is None:
        raise ImportError("the compiled contact solve needs numba (pip install numba)")
    if newton is not None and compiled is not False:
        converged, delta, p = newton(a, coupling, float(c_h), delta, stiffness, base_force, float(size_a),
                                     iterations, _EPS)
    else:
        converged, delta, p = _newton_numpy(a, coupling, c_h, delta, stiffness, base_force, size_a, iterations)
    if converged:
        return delta, p
    return _gauss_seidel(a, coupling, c_h, delta, lambda d: _tolerances(d, size_a, stiffness, base_force, c_h))


def _tolerances(d, size_a, stiffness, base_force, c_h):
    """(compression, force) tolerances: rounding of a and delta (and of coupling @ P =
    a - delta) bounds what any iteration can reach."""
    floor = 32 * _EPS * (size_a + np.abs(d).max())
    return max(base_force / stiffness, floor), max(base_force, floor * 1.5 * c_h * math.sqrt(max(d.max(), 0.0)))


def _newton_numpy(a, coupling, c_h, delta, stiffness, base_force, size_a, iterations):
    """The Newton loop of solve_contact: (converged, delta, p)."""
    eye = np.eye(a.size)
    p = _hertz(delta, c_h)
    r = delta + coupling @ p - a
    for _ in range(iterations):
        slope = 1.5 * c_h * np.sqrt(np.maximum(delta, 0.0))
        # LAPACK's dgesv directly: numpy.linalg.solve costs five times more on a 4 x 4.
        _, _, step, info = dgesv(eye + coupling * slope, r)
        if info != 0 or not np.all(np.isfinite(step)):
            break
        trial = delta - step
        p_trial = _hertz(trial, c_h)
        # Converged when the full Newton correction itself is negligible, in compression
        # and in force (a damped step being small proves nothing).
        tol_d, tol_p = _tolerances(trial, size_a, stiffness, base_force, c_h)
        if np.abs(step).max() <= tol_d and np.abs(p_trial - p).max() <= tol_p:
            return True, trial, p_trial
        r_trial = trial + coupling @ p_trial - a
        # Backtracking on |R| for coupled wheels; one wheel alone never needs it.
        lam, norm = 1.0, r @ r
        while r_trial @ r_trial > (1 - 1e-4 * lam) ** 2 * norm and lam > 1 / 64:
            lam /= 2
            trial = delta - lam * step
            p_trial = _hertz(trial, c_h)
            r_trial = trial + coupling @ p_trial - a
        delta, p, r = trial, p_trial, r_trial
    return False, delta, p


def _hertz(delta: np.ndarray, c_h: float) -> np.ndarray:
    """hertz_force without its input conversion: the inner loop of every step."""
    return c_h * np.maximum(delta, 0.0) ** 1.5


def _gauss_seidel(a, coupling, c_h, delta, tolerances):
    """The fallback of solve_contact: wheel by wheel, the others' forces held."""
    delta = delta.copy()
    p = _hertz(delta, c_h)
    diagonal = np.diag(coupling)
    if np.any(diagonal < 0):
        raise ContactNotConverged(f"the contact coupling has a negative diagonal {diagonal.tolist()} m/N")
    change = math.inf
    for _ in range(FALLBACK_SWEEPS):
        previous_d, previous_p = delta.copy(), p.copy()
        with np.errstate(over="ignore", invalid="ignore"):  # divergence is reported below
            for i in range(a.size):
                b = a[i] - coupling[i] @ p + diagonal[i] * p[i]
                delta[i] = _one_wheel(float(b), float(diagonal[i]), c_h)
                p[i] = c_h * max(delta[i], 0.0) ** 1.5
        if not (np.all(np.isfinite(delta)) and np.all(np.isfinite(p))):
            raise ContactNotConverged(f"the contact iteration diverged from compressions {previous_d.tolist()} m, "
                                      f"forces {previous_p.tolist()} N")
        tol_d, tol_p = tolerances(delta)
        change = np.abs(p - previous_p).max()
        if np.abs(delta - previous_d).max() <= tol_d and change <= tol_p:
            return delta, p
    raise ContactNotConverged(f"contact not converged by Newton nor by {FALLBACK_SWEEPS} fallback "
                              f"sweeps: compressions {delta.tolist()} m, forces {p.tolist()} N, "
                              f"last change {change:.3g} N")


def _one_wheel(b: float, alpha: float, c_h: float) -> float:
    """The root of d + alpha c_h max(d, 0)^1.5 = b.  The left side increases and is convex,
    so Newton from d = b (at or right of the root) decreases monotonically onto it."""
    if not b > 0 or alpha == 0 or not math.isfinite(b):
        return b  # no force (nothing pushes the wheel and rail apart), or nothing to solve
    d = b
    try:
        for _ in range(100):
            g = d + alpha * c_h * d ** 1.5 - b
            new = d - g / (1 + 1.5 * alpha * c_h * math.sqrt(d))
            if not new < d:  # monotone: no further decrease means rounding level reached
                return d
            d = new
    except OverflowError:
        return math.inf  # a diverging sweep; the caller reports it
    return d


def _wheel_vector(values, name: str) -> np.ndarray:
    """Four finite numbers, one per wheel, or a VehicleError (a ValueError) naming `name`."""
    try:
        array = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise VehicleError(f"{name} = {values!r}: must be 4 numbers (m, downward), one per wheel") from None
    if array.shape != (N_WHEELS,):
        raise VehicleError(f"{name} has shape {array.shape}: must be 4 numbers (m, downward), one per wheel")
    bad = np.flatnonzero(~np.isfinite(array))
    if bad.size:
        i = int(bad[0])
        raise VehicleError(f"{name}[{i}] = {float(array[i])!r}: must be a finite number (m, downward) for wheel {i + 1}")
    return array


def _irregularity_function(irregularity):
    if irregularity is None:
        return None
    at = getattr(irregularity, "at", None)
    if callable(at):
        return at
    if callable(irregularity):
        return irregularity
    raise VehicleError(f"irregularity = {irregularity!r}: must be None (smooth rail), an object with .at(x) "
                       "(vehicle_models.irregularity.Irregularity) or a callable r(x) in m, positive downward")


class VehicleDynamics:
    """The 10-DOF vehicle stepped in time against a track it meets through the contact.

    vehicle: a :class:`~vehicle_models.vehicle.Vehicle`; dt (s): the fixed step; motion: a
    :class:`Motion`; c_h (N/m^1.5): Hertz coefficient of one wheel; irregularity: None (a
    smooth rail), an object with ``.at(x)`` (an Irregularity) or a callable r(x), given the
    four wheel positions as an array and returning r in m, positive downward; compliance:
    the track's instantaneous compliance, a scalar or 4 x 4 (m/N, see the module); t0 (s):
    the start time; compiled: False runs the numpy step even where numba is installed.

    It starts in static equilibrium on a rigid rail; :meth:`equilibrate` puts it in
    equilibrium on a deflected one, :meth:`set_state` anywhere else.  Each :meth:`step`
    takes the track's free rail displacement and returns the forces the track holds.

    >>> from vehicle_models.vehicle import load_vehicle
    >>> dyn = VehicleDynamics(load_vehicle("acela-coach"), 1e-4, Motion(0.0, 40.0), compliance=2e-10)
    >>> dyn.equilibrate(np.full(4, 1e-3))    # a rail pushed 1 mm down under every wheel
    >>> F = dyn.step(np.full(4, 1e-3) - 2e-10 * dyn.contact_force)
    >>> bool(np.allclose(F, dyn.static_wheel_forces, rtol=1e-9)), dyn.wheel_positions().round(3).tolist()
    (True, [10.57, 7.573, -7.566, -10.562])
    """

    def __init__(self, vehicle: Vehicle, dt: float, motion: Motion, c_h: float = DEFAULT_C_H,
                 irregularity=None, compliance=0.0, t0: float = 0.0, compiled: bool = True):
        if not isinstance(vehicle, Vehicle):
            raise VehicleError(f"vehicle = {vehicle!r}: must be a vehicle_models.vehicle.Vehicle")
        if not isinstance(motion, Motion):
            raise VehicleError(f"motion = {motion!r}: must be a Motion(x0, speed, acceleration)")
        for name, value in (("dt", dt), ("c_h", c_h)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
                unit = "s" if name == "dt" else "N/m^1.5"
                raise VehicleError(f"{name} = {value!r}: must be a finite number > 0 ({unit})")
        if isinstance(t0, bool) or not isinstance(t0, (int, float)) or not math.isfinite(t0):
            raise VehicleError(f"t0 = {t0!r}: must be a finite time (s)")
        self.vehicle, self.motion = vehicle, motion
        # The compiled step (vehicle_models.compiled) when numba is installed; False runs
        # the numpy step, the reference the tests hold it to.
        self.compiled = bool(compiled)
        self.dt, self.c_h, self.t0 = float(dt), float(c_h), float(t0)
        motion.speed_at(self.t0)
        self._r = _irregularity_function(irregularity)
        self._offsets = vehicle.wheelset_offsets()
        self._m, self._c, self._k = matrices(vehicle)
        self._gravity = gravity_loads(vehicle)
        self._static = static_wheel_forces(vehicle) / 2
        self._force_scale = float(self._static.mean())
        # The contact stiffness at that force: the scale of solve_contact's convergence test.
        self._contact_stiffness = float(hertz_stiffness(self._force_scale, self.c_h))

        # Newmark in increments: (K + 2C/dt + 4M/dt^2) dq = f_{n+1} - K q + (4M/dt + C) qd + M qdd,
        # which at rest in equilibrium gives dq = 0 to rounding (not the difference of two
        # large numbers, as the total form would).
        h = self.dt
        effective = self._k + 2 / h * self._c + 4 / h ** 2 * self._m
        inverse = scipy.linalg.cho_solve(scipy.linalg.cho_factor(effective), np.eye(10))
        self._predict = inverse @ np.hstack([-self._k, 4 / h * self._m + self._c, self._m])
        self._predict_gravity = inverse @ self._gravity
        # Increment per newton of per-wheel contact force: the wheelset feels 2 P, upward.
        self._flex = 2 * inverse[:, WHEELSETS]
        self._system = np.hstack([self._predict, self._predict_gravity[:, None], self._flex])
        self._params = np.zeros(PARAMETER_SIZE)
        self._set_parameters(irregularity)
        self.compliance = compliance

        # The state (layout compiled.STATE) and the buffer the next step writes into; a
        # step taken is copied back, so the state keeps its array (see stepper).
        self._s, self._next = np.zeros(STATE_SIZE), np.zeros(STATE_SIZE)
        self.equilibrate(np.zeros(N_WHEELS))

    def _set_parameters(self, irregularity) -> None:
        """What the compiled step is given; an irregularity it cannot evaluate itself (a
        callable) is evaluated here and handed in (r_given)."""
        p, at = self._params, PARAMETERS
        p[at["dt"]], p[at["c_h"]], p[at["stiffness"]], p[at["eps"]] = self.dt, self.c_h, self._contact_stiffness, _EPS
        p[at["t0"]], p[at["x0"]] = self.t0, self.motion.x0
        p[at["speed"]], p[at["acceleration"]] = self.motion.speed, self.motion.acceleration
        p[at["offsets"]:at["offsets"] + N_WHEELS] = self._offsets
        if isinstance(irregularity, Irregularity):
            irregularity = RailIrregularity(irregularity)
        self._profile = np.zeros(0), np.zeros(0)
        self._r_given = irregularity is not None and not isinstance(irregularity, RailIrregularity)
        p[at["r_given"]] = float(self._r_given)
        if isinstance(irregularity, RailIrregularity):
            p[at["scale"]], p[at["amplitude"]] = irregularity.scale, irregularity.amplitude
            p[at["wavenumber"]] = irregularity.wavenumber
            self._profile = irregularity.profile_table

    # --- configuration ---------------------------------------------------------------

    @property
    def compliance(self):
        """The track's instantaneous compliance (m/N): scalar or 4 x 4, as given.  It may
        be changed between steps (for instance as the wheels' place in the sleeper bay
        changes it)."""
        return self._compliance if isinstance(self._compliance, float) else self._compliance.copy()

    @compliance.setter
    def compliance(self, value):
        c = np.asarray(value, dtype=float)
        if c.ndim == 0:
            matrix = float(c) * np.eye(N_WHEELS)
        elif c.shape == (N_WHEELS, N_WHEELS):
            matrix = c.copy()
        else:
            raise VehicleError(f"compliance has shape {c.shape}: must be a scalar or 4 x 4 (m/N)")
        if not np.all(np.isfinite(matrix)):
            raise VehicleError(f"compliance = {value!r}: must be finite (m/N)")
        # A passive track does work on no one: a force F held over one step from rest puts
        # F . (compliance F) >= 0 into it, so the symmetric part is positive semidefinite.
        # That also makes every step's contact problem have exactly one solution.
        lowest = np.linalg.eigvalsh((matrix + matrix.T) / 2).min()
        if lowest < -1e-9 * np.abs(matrix).max():
            raise VehicleError(f"compliance = {value!r}: its symmetric part has the eigenvalue {lowest:.3g} m/N < 0; "
                               "a passive track's instantaneous compliance is positive semidefinite")
        self._compliance = float(c) if c.ndim == 0 else matrix
        self._compliance_matrix = matrix
        # Compression lost per newton of P^{n+1}: the wheelset rises by flex, the rail falls by
        # half the compliance (the held force is the average of the step's end forces).
        self._coupling = self._flex[WHEELSETS] + matrix / 2
        self._contact = np.hstack([matrix, self._coupling])

    # --- state -----------------------------------------------------------------------

    @property
    def time(self) -> float:
        """Current time t_n = t0 + n dt (s), computed, not accumulated."""
        return self.t0 + self.steps * self.dt

    @property
    def steps(self) -> int:
        return int(self._s[STATE["steps"]])

    @property
    def q(self) -> np.ndarray:
        """Displacements (10,) in the DOF order of vehicle_models.vehicle (m, rad; downward)."""
        return self._s[STATE["q"]].copy()

    @property
    def qd(self) -> np.ndarray:
        return self._s[STATE["qd"]].copy()

    @property
    def qdd(self) -> np.ndarray:
        return self._s[STATE["qdd"]].copy()

    @property
    def contact_force(self) -> np.ndarray:
        """P at the current time, per wheel on the modelled rail (N, compression positive)."""
        return self._s[STATE["p"]].copy()

    @property
    def compression(self) -> np.ndarray:
        """delta = z_w - u - r at the current time (m); <= 0 where the wheel is off the rail."""
        return self._s[STATE["delta"]].copy()

    @property
    def in_contact(self) -> np.ndarray:
        return self._s[STATE["delta"]] > 0

    @property
    def rail_displacement(self) -> np.ndarray:
        """u under each wheel at the current time (m, downward), as the contact saw it."""
        return self._s[STATE["u"]].copy()

    @property
    def wheel_displacement(self) -> np.ndarray:
        return self._s[STATE["q"]][WHEELSETS].copy()

    def write_state(self, into: np.ndarray, slots, entries) -> None:
        """into[slots] = the state vector's entries (layout compiled.STATE): a caller's
        outputs in one indexing, as the vehicle FMU takes them every step."""
        into[slots] = self._s[entries]

    @property
    def car_body_acceleration(self) -> float:
        """Car-body bounce acceleration (m/s^2, downward) at its centre."""
        return float(self._s[STATE["qdd"]][0])

    @property
    def bogie_accelerations(self) -> np.ndarray:
        """Bounce accelerations of bogies 1 and 2 (m/s^2, downward)."""
        return self._s[STATE["qdd"]][[2, 4]].copy()

    @property
    def static_wheel_forces(self) -> np.ndarray:
        """Static contact force per wheel on the modelled rail (N): half the wheelset's."""
        return self._static.copy()

    def wheel_positions(self, t: float | None = None) -> np.ndarray:
        """Positions x (m) of wheels 1 to 4 at time t (default: the current time)."""
        if t is None:
            return self._s[STATE["x"]].copy()
        return self.motion.position(t) + self._offsets

    def irregularity_now(self) -> np.ndarray:
        """The irregularity r (m, downward) under wheels 1 to 4 at the current time."""
        return self._s[STATE["r"]].copy()

    def _irregularity(self, x: np.ndarray) -> np.ndarray:
        if self._r is None:
            return np.zeros(N_WHEELS)
        r = self._r(x)
        if type(r) is np.ndarray and r.shape == (N_WHEELS,) and r.dtype == float and all(map(math.isfinite, r.tolist())):
            return r  # the quick test first: the step calls this every step
        r = np.asarray(r, dtype=float)
        if r.shape != (N_WHEELS,):
            r = np.broadcast_to(r, (N_WHEELS,)) if r.ndim == 0 else r
        if r.shape != (N_WHEELS,) or not all(map(math.isfinite, r.tolist())):
            raise VehicleError(f"irregularity at x = {x.tolist()} m gave {r!r}: must be 4 finite numbers (m)")
        return r

    def equilibrate(self, rail_displacement) -> None:
        """Static equilibrium, K q = gravity - 2 B P(q) with Hertz contact, on a rail displaced
        by rail_displacement[i] (m, downward) under wheel i and the irregularity at the
        current wheel positions.  Sets q, qd = qdd = 0 and the contact forces.  Solved by
        Newton on all ten DOFs from the statically determinate answer (each wheel carrying
        its static force), so a vehicle that is not determinate is handled too."""
        u = _wheel_vector(rail_displacement, "rail_displacement")
        x = self.motion.position(self.time) + self._offsets
        r = self._irregularity(x)
        base = u + r
        k, f = self._k, self._gravity
        q = np.zeros(10)
        q[WHEELSETS] = base + static_compression(self._static, self.c_h)
        q[BODY] = np.linalg.solve(k[BODY, BODY], f[BODY] - k[BODY, WHEELSETS] @ q[WHEELSETS])
        tolerance = FORCE_TOLERANCE * self._force_scale
        for _ in range(NEWTON_ITERATIONS):
            delta = q[WHEELSETS] - base
            p = hertz_force(delta, self.c_h)
            residual = k @ q - f
            residual[WHEELSETS] += 2 * p
            floor = 16 * _EPS * float((np.abs(k) @ np.abs(q) + np.abs(f)).max())
            if np.abs(residual).max() <= max(tolerance, floor):
                break
            jacobian = k.copy()
            jacobian[WHEELSETS, WHEELSETS] += np.diag(3 * self.c_h * np.sqrt(np.where(delta > 0, delta, 0.0)))
            try:
                q = q - np.linalg.solve(jacobian, residual)
            except np.linalg.LinAlgError:
                raise VehicleError(f"equilibrate at t = {self.time:g} s: no static equilibrium with every wheel "
                                   f"on the rail (compressions {delta.tolist()} m)") from None
        else:
            raise VehicleError(f"equilibrate at t = {self.time:g} s: Newton did not converge "
                               f"(force residual {np.abs(residual).max():.3g} N)")
        if np.any(p <= 0):
            raise VehicleError(f"equilibrate at t = {self.time:g} s: a wheel leaves the rail (forces {p.tolist()} N)")
        self._set_state(q, np.zeros(10), np.zeros(10), p, delta, u, x, r)

    def _set_state(self, q, qd, qdd, p, delta, u, x, r) -> None:
        s = self._s
        for name, value in (("q", q), ("qd", qd), ("qdd", qdd), ("p", p), ("delta", delta), ("u", u), ("x", x),
                            ("r", r)):
            s[STATE[name]] = value
        s[STATE["held"]] = p  # at rest, or as if the last step had held the force it ends with

    def set_state(self, q, qd, rail_displacement) -> None:
        """Start from displacements q and velocities qd (10,) with the rail displaced by
        rail_displacement (4,) under the wheels at the current time: the contact forces
        follow from Hertz, the accelerations from the equations of motion."""
        q, qd = (np.asarray(a, dtype=float) for a in (q, qd))
        if q.shape != (10,) or qd.shape != (10,) or not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
            raise VehicleError(f"set_state: q and qd must be 10 finite numbers each; shapes {q.shape}, {qd.shape}")
        u = _wheel_vector(rail_displacement, "rail_displacement")
        x = self.motion.position(self.time) + self._offsets
        r = self._irregularity(x)
        delta = q[WHEELSETS] - u - r
        p = hertz_force(delta, self.c_h)
        load = self._gravity - self._c @ qd - self._k @ q
        load[WHEELSETS] -= 2 * p
        self._set_state(q, qd, np.linalg.solve(self._m, load), p, delta, u, x, r)

    # --- the step --------------------------------------------------------------------

    def step(self, rail_free) -> np.ndarray:
        """Advance from t_n to t_{n+1} given the rail displacement under each wheel at
        t_{n+1} due to earlier steps (m, downward); returns F^n = (P^n + P^{n+1}) / 2 (N per
        wheel), the force the track holds over [t_n, t_{n+1}) at the positions of t_n.  A
        step that fails leaves the state as it was."""
        if self.try_step(rail_free):
            return self._s[STATE["held"]].copy()
        return self._numpy_step(rail_free)

    def try_step(self, rail_free) -> bool:
        """The step in one compiled call, if it can be taken so; False leaves the state as it
        was, and :meth:`step` then takes it in numpy and says what is wrong, if anything."""
        if not (travel_into is not None and self.compiled and type(rail_free) is np.ndarray
                and rail_free.shape == (N_WHEELS,) and rail_free.dtype == float):
            return False
        self._newton_settings()
        if self._r_given:
            x = self.motion.position(self.t0 + (self.steps + 1) * self.dt) + self._offsets
            self._next[STATE["r"]] = self._irregularity(x)
        return travel_into(self._s, self._next, rail_free, self._system, self._contact, self._params, *self._profile,
                           _NO_OUTPUTS, _NO_SLOTS, _NO_SLOTS)

    def stepper(self, rail_free, into, slots, entries):
        """try_step(rail_free) and then write_state(into, slots, entries), as one compiled
        call of no arguments on these very arrays (rail_free read, `into` written at every
        call), for a caller that keeps its inputs and outputs in place, as the vehicle FMU
        does; it returns whether the step was taken (if not, :meth:`step` takes it and says
        what is wrong).  None where the compiled step cannot take this vehicle's steps (no
        numba, an irregularity given as a function).  The Newton settings are read now.

        >>> from vehicle_models.vehicle import load_vehicle
        >>> d = VehicleDynamics(load_vehicle("acela-coach"), 1e-4, Motion(0.0, 50.0))
        >>> rail, out = np.zeros(4), np.zeros(4)
        >>> step = d.stepper(rail, out, np.arange(4), np.arange(STATE["x"].start, STATE["x"].stop))
        >>> step is None or (step() and d.steps == 1 and bool(np.allclose(out, d.wheel_positions())))
        True
        """
        arrays = (rail_free, into, slots, entries)
        kinds = (float, float, np.int64, np.int64)
        if not all(type(a) is np.ndarray and a.dtype == kind and a.ndim == 1 and a.flags.c_contiguous
                   for a, kind in zip(arrays, kinds)) or rail_free.size != N_WHEELS or slots.size != entries.size:
            raise ValueError("stepper: C-ordered 1-D arrays of 4 float rail displacements, float outputs and "
                             "int64 slots and state entries of one size")
        if travel_into is None or not self.compiled or self._r_given:
            return None
        self._newton_settings()
        return bind(self._s, self._next, rail_free, self._system, self._contact, self._params, *self._profile,
                    into, slots, entries)

    def _newton_settings(self) -> None:
        # Module settings, so that a test can change them.
        p = self._params
        p[PARAMETERS["iterations"]] = NEWTON_ITERATIONS
        p[PARAMETERS["base_force"]] = FORCE_TOLERANCE * self._force_scale

    def _numpy_step(self, rail_free) -> np.ndarray:
        free = _wheel_vector(rail_free, "rail_free")
        s, new, h = self._s, self._next, self.dt
        q, qd, qdd, p0 = (s[STATE[k]] for k in ("q", "qd", "qdd", "p"))
        t_next = self.t0 + (self.steps + 1) * h
        x_next = self.motion.position(t_next) + self._offsets
        r_next = self._irregularity(x_next)
        increment = self._predict_gravity + self._predict @ s[:30]
        # The compression at t_{n+1} if P^{n+1} were zero; the coupling takes it from there.
        a = q[WHEELSETS] + increment[WHEELSETS] - free - self._compliance_matrix @ p0 / 2 - r_next
        try:
            delta, p = solve_contact(a, self._coupling, self.c_h, self._force_scale, start=p0,
                                     compiled=self.compiled and newton is not None)
        except ContactNotConverged as exc:
            raise ContactNotConverged(f"step from t = {self.time:.9g} s to {t_next:.9g} s: {exc}") from None
        increment -= self._flex @ p
        held = (p0 + p) / 2
        new[STATE["qdd"]] = 4 / h ** 2 * increment - 4 / h * qd - qdd
        new[STATE["qd"]] = 2 / h * increment - qd
        new[STATE["q"]] = q + increment
        new[STATE["p"]], new[STATE["delta"]], new[STATE["held"]] = p, delta, held
        new[STATE["u"]] = free + self._compliance_matrix @ held
        new[STATE["x"]], new[STATE["r"]] = x_next, r_next
        new[STATE["steps"]] = s[STATE["steps"]] + 1
        s[:] = new
        return held


def linear_contact_forces(vehicle: Vehicle, track_receptance, omega, roughness, c_h: float = DEFAULT_C_H,
                          static_force=None) -> np.ndarray:
    """Dynamic contact forces (n_omega, 4), complex (N per wheel), for linearised contact
    under a harmonic roughness (DESIGN section 2.7; Gao 2016, eq. 3-29 and 3-30).

    Signs, all per wheel on the modelled rail, displacements downward, time dependence
    e^{+i omega t}: the compression is delta = z_w - u - r (vehicle_models.contact), and its
    dynamic part carries p = k_H delta with k_H = hertz_stiffness(static_force).  The force
    p pushes the wheel up and the rail down, so z_w = -G_V p with G_V = wheel_receptance
    (wheel displacement per unit DOWNWARD force per wheel, both wheels of the wheelset
    loaded) and u = G_T p.  Then p / k_H = -G_V p - G_T p - r, that is

        P = -(G_V + G_T + I / k_H)^{-1} r,

    where the dissertation's P = (G_V + G_T + 1/k_H)^{-1} r has no minus sign: here r is
    positive DOWNWARD (a dip), and a dip unloads the wheel.

    track_receptance: (n_omega, 4, 4), or anything that broadcasts to it (0 for a rigid
    rail), m/N per wheel; omega (rad/s, non-zero); roughness: complex amplitudes r_i (m)
    per wheel, (4,) or (n_omega, 4); static_force: per wheel (N), default the vehicle's
    static_wheel_forces / 2.

    >>> from vehicle_models.vehicle import load_vehicle
    >>> v = load_vehicle("regional-coach")
    >>> P = linear_contact_forces(v, 0.0, [2 * np.pi * 5000], np.full(4, 1e-7))
    >>> # far above every vehicle mode a wheel is half a bare wheelset, m = m_w / 2, and a
    >>> # dip of depth r unloads it by r / (1 / k_H - 1 / (m omega^2))
    >>> k_h, m = hertz_stiffness(static_wheel_forces(v)[0] / 2), v.wheelset_mass / 2
    >>> bool(np.allclose(P, -1e-7 / (1 / k_h - 1 / (m * (2 * np.pi * 5000) ** 2)), rtol=1e-3))
    True
    """
    omega = np.atleast_1d(np.asarray(omega, dtype=float))
    g_v = wheel_receptance(vehicle, omega)
    g_t = np.broadcast_to(np.asarray(track_receptance, dtype=complex), g_v.shape)
    force = static_wheel_forces(vehicle) / 2 if static_force is None else static_force
    k_h = np.broadcast_to(hertz_stiffness(force, c_h), (N_WHEELS,))
    r = np.broadcast_to(np.asarray(roughness, dtype=complex), (omega.size, N_WHEELS))
    system = g_v + g_t + np.diag(1 / k_h)[None]
    return -np.linalg.solve(system, r[..., None])[..., 0]
