"""The vehicle's step, as loops a compiler can take: the Newton iteration of the contact
solve, the whole Newmark step around it, and the step of a moving vehicle (its wheel
positions and the rail irregularity under them, then the Newmark step) in one call.

The same arithmetic as :func:`vehicle_models.dynamics.solve_contact` (which documents
the method: Newton on the compressions, a backtracking line search, the same convergence
test) and :meth:`vehicle_models.dynamics.VehicleDynamics.step`.  Compiled with numba when
numba is installed; the tests hold it equal to the numpy code.  Without numba `newton`,
`travel` and `travel_into` are None and the numpy code runs.
"""
import functools
import math

import numpy as np

try:
    import numba
except ImportError:  # solve_contact keeps its numpy loop
    numba = None


def _newton(a, coupling, c_h, delta, stiffness, base_force, size_a, iterations, eps):
    """(converged, delta, p): Newton from `delta` on delta + coupling @ P(delta) = a."""
    n = a.size
    delta = delta.copy()
    p = np.empty(n)
    r = np.empty(n)
    jacobian = np.empty((n, n))
    step = np.empty(n)
    trial = np.empty(n)
    p_trial = np.empty(n)
    r_trial = np.empty(n)
    _hertz(delta, c_h, p)
    _residual(delta, p, coupling, a, r)
    for _ in range(iterations):
        for i in range(n):
            for k in range(n):
                jacobian[i, k] = coupling[i, k] * 1.5 * c_h * math.sqrt(max(delta[k], 0.0))
            jacobian[i, i] += 1.0
        if not _solve(jacobian, r, step):
            break
        for i in range(n):
            trial[i] = delta[i] - step[i]
        _hertz(trial, c_h, p_trial)
        # The tolerances of solve_contact: rounding of a and delta bounds what any
        # iteration can reach.
        size_d, top, move_d, move_p = 0.0, 0.0, 0.0, 0.0
        for i in range(n):
            size_d = max(size_d, abs(trial[i]))
            top = max(top, trial[i])
            move_d = max(move_d, abs(step[i]))
            move_p = max(move_p, abs(p_trial[i] - p[i]))
        floor = 32 * eps * (size_a + size_d)
        tol_d = max(base_force / stiffness, floor)
        tol_p = max(base_force, floor * 1.5 * c_h * math.sqrt(top))
        if move_d <= tol_d and move_p <= tol_p:
            return True, trial, p_trial
        _residual(trial, p_trial, coupling, a, r_trial)
        lam, norm = 1.0, _dot(r, r)
        while _dot(r_trial, r_trial) > (1 - 1e-4 * lam) ** 2 * norm and lam > 1 / 64:
            lam /= 2
            for i in range(n):
                trial[i] = delta[i] - lam * step[i]
            _hertz(trial, c_h, p_trial)
            _residual(trial, p_trial, coupling, a, r_trial)
        for i in range(n):
            delta[i], p[i], r[i] = trial[i], p_trial[i], r_trial[i]
    return False, delta, p


def _hertz(delta, c_h, out):
    for i in range(delta.size):
        out[i] = c_h * max(delta[i], 0.0) ** 1.5


def _residual(delta, p, coupling, a, out):
    for i in range(delta.size):
        total = delta[i] - a[i]
        for k in range(delta.size):
            total += coupling[i, k] * p[k]
        out[i] = total


def _dot(x, y):
    total = 0.0
    for i in range(x.size):
        total += x[i] * y[i]
    return total


def _solve(matrix, rhs, out) -> bool:
    """Gaussian elimination with partial pivoting on copies; False if singular or not finite."""
    n = rhs.size
    m = matrix.copy()
    b = rhs.copy()
    for c in range(n):
        pivot = c
        for i in range(c + 1, n):
            if abs(m[i, c]) > abs(m[pivot, c]):
                pivot = i
        if m[pivot, c] == 0.0 or not math.isfinite(m[pivot, c]):
            return False
        if pivot != c:
            for k in range(n):
                m[c, k], m[pivot, k] = m[pivot, k], m[c, k]
            b[c], b[pivot] = b[pivot], b[c]
        for i in range(c + 1, n):
            factor = m[i, c] / m[c, c]
            for k in range(c, n):
                m[i, k] -= factor * m[c, k]
            b[i] -= factor * b[c]
    for i in range(n - 1, -1, -1):
        total = b[i]
        for k in range(i + 1, n):
            total -= m[i, k] * out[k]
        out[i] = total / m[i, i]
        if not math.isfinite(out[i]):
            return False
    return True


def _advance(q, qd, qdd, p0, free, r_next, predict, predict_gravity, flex, compliance, coupling, h, c_h,
             stiffness, base_force, iterations, eps, body, wheels) -> bool:
    """One Newmark step with the contact; whether it converged.  Writes the new q, qd, qdd
    into the rows of `body` (3, n) and the new P, delta, u and the held force into the rows
    of `wheels` (4, w): arrays the caller made, so nothing is boxed on the way back."""
    n, w = q.size, p0.size
    increment = predict_gravity.copy()
    for i in range(n):
        total = 0.0
        for k in range(n):
            total += predict[i, k] * q[k] + predict[i, n + k] * qd[k] + predict[i, 2 * n + k] * qdd[k]
        increment[i] += total
    a = np.empty(w)
    start = np.empty(w)
    size_a = 0.0
    for i in range(w):
        total = 0.0
        for k in range(w):
            total += compliance[i, k] * p0[k]
        a[i] = q[n - w + i] + increment[n - w + i] - free[i] - total / 2 - r_next[i]
        size_a = max(size_a, abs(a[i]))
    for i in range(w):
        total = 0.0
        for k in range(w):
            total += coupling[i, k] * p0[k]
        start[i] = a[i] - total
    converged, delta, p = _newton(a, coupling, c_h, start, stiffness, base_force, size_a, iterations, eps)
    for i in range(n):
        total = 0.0
        for k in range(w):
            total += flex[i, k] * p[k]
        increment[i] -= total
        body[0, i] = q[i] + increment[i]
        body[1, i] = 2 / h * increment[i] - qd[i]
        body[2, i] = 4 / h ** 2 * increment[i] - 4 / h * qd[i] - qdd[i]
    for i in range(w):
        wheels[0, i], wheels[1, i], wheels[3, i] = p[i], delta[i], (p0[i] + p[i]) / 2
    for i in range(w):
        total = free[i]
        for k in range(w):
            total += compliance[i, k] * wheels[3, k]
        wheels[2, i] = total
    return converged


# The state of the vehicle in one vector, so that a step reads one array and writes another:
# q, qd, qdd (10 each), then per wheel P, delta, u, the held force, x and r (4 each), then
# the number of steps taken.
STATE = {"q": slice(0, 10), "qd": slice(10, 20), "qdd": slice(20, 30), "p": slice(30, 34),
         "delta": slice(34, 38), "u": slice(38, 42), "held": slice(42, 46), "x": slice(46, 50),
         "r": slice(50, 54), "steps": 54}
STATE_SIZE = 55
# What the step is given, in one vector (PARAMETERS[name] is its index; offsets take 4).
PARAMETERS = {"dt": 0, "c_h": 1, "stiffness": 2, "base_force": 3, "iterations": 4, "eps": 5, "t0": 6, "x0": 7,
              "speed": 8, "acceleration": 9, "offsets": 10, "r_given": 14, "scale": 15, "amplitude": 16,
              "wavenumber": 17}
PARAMETER_SIZE = 18
# travel's answers other than TAKEN: the step is left to the numpy code, which says why.
TAKEN, NOT_CONVERGED, RAIL_NOT_FINITE, OUTSIDE_PROFILE, REVERSING = range(5)


# The indices as the compiled step reads them (numba takes global integers as constants).
_Q, _QD, _QDD, _P, _X, _R = (STATE[k].start for k in ("q", "qd", "qdd", "p", "x", "r"))
_STEPS = STATE["steps"]
(_DT, _C_H, _STIFFNESS, _BASE_FORCE, _ITERATIONS, _EPS, _T0, _X0, _SPEED, _ACCELERATION, _OFFSETS, _R_GIVEN, _SCALE,
 _AMPLITUDE, _WAVENUMBER) = PARAMETERS.values()


def _travel(s, new, free, system, contact, params, profile_x, profile_r) -> int:
    """The step of VehicleDynamics from state `s` into `new` (layout STATE), the rail's free
    displacement `free` given: the wheel positions at the step's end from the prescribed
    motion, the irregularity there (scale x the profile plus the harmonic, unless r_given:
    then new's r is the caller's), then the Newmark step.  system is [predict |
    predict_gravity | flex] (10, 35), contact [compliance | coupling] (4, 8).  Returns TAKEN,
    or why not, with `s` untouched."""
    n, w = 10, free.size
    for i in range(w):
        if not math.isfinite(free[i]):
            return RAIL_NOT_FINITE
    h, speed, acceleration = params[_DT], params[_SPEED], params[_ACCELERATION]
    t = params[_T0] + (s[_STEPS] + 1.0) * h
    # Motion.position and its test for a train that would reverse, in the same arithmetic.
    if speed + acceleration * t < -1e-12 * (abs(speed) + abs(acceleration * t)):
        return REVERSING
    centre = params[_X0] + speed * t + 0.5 * acceleration * t * t
    for i in range(w):
        x = centre + params[_OFFSETS + i]
        new[_X + i] = x
        if params[_R_GIVEN] == 0.0:
            r = 0.0
            if profile_x.size:
                if not (profile_x[0] <= x <= profile_x[-1]):
                    return OUTSIDE_PROFILE
                r = params[_SCALE] * np.interp(x, profile_x, profile_r)
            if params[_AMPLITUDE] != 0.0:
                r += params[_AMPLITUDE] * math.cos(params[_WAVENUMBER] * x)
            new[_R + i] = r
    if not _advance(s[_Q:_Q + n], s[_QD:_QD + n], s[_QDD:_QDD + n], s[_P:_P + w], free, new[_R:_R + w],
                    system[:, 0:3 * n], system[:, 3 * n], system[:, 3 * n + 1:3 * n + 1 + w], contact[:, 0:w],
                    contact[:, w:2 * w], h, params[_C_H], params[_STIFFNESS], params[_BASE_FORCE],
                    int(params[_ITERATIONS]), params[_EPS], new[_Q:_Q + 3 * n].reshape((3, n)),
                    new[_P:_P + 4 * w].reshape((4, w))):
        return NOT_CONVERGED
    new[_STEPS] = s[_STEPS] + 1.0
    return TAKEN


def _travel_into(s, new, free, system, contact, params, profile_x, profile_r, into, slots, entries) -> bool:
    """travel, then, if taken, the new state copied into s (the caller's state keeps its
    array) and its entries[k] written to into[slots[k]] (the outputs of a vehicle FMU);
    whether the step was taken."""
    if travel(s, new, free, system, contact, params, profile_x, profile_r) != TAKEN:
        return False
    s[:] = new
    for k in range(slots.size):
        into[slots[k]] = s[entries[k]]
    return True


def bind(*args):
    """travel_into on these arguments as a function of none, on the compiled function for
    their types: a call then skips the dispatcher's typing of every argument.  The
    arguments are arrays read and written in place, so their types never change."""
    return functools.partial(travel_into.compile(tuple(numba.typeof(a) for a in args)), *args)


def warm_up() -> None:
    """Compile the step, or load it from numba's cache, on a free wheelset-like system of
    the right kinds and shapes: the first step of a run then costs what the others do."""
    if travel is None:
        return
    params = np.zeros(PARAMETER_SIZE)
    params[:6] = 1e-4, 9.4e10, 1.4e9, 1e-3, 20, 2.2e-16
    state = np.zeros(STATE_SIZE)
    state[30:34] = 1e5
    contact = np.hstack([np.eye(4), np.eye(4)]) * 1e-9
    travel(state, np.zeros(STATE_SIZE), np.zeros(4), np.zeros((10, 35)), contact, params, np.zeros(0), np.zeros(0))
    slots = np.zeros(1, dtype=np.int64)
    bind(state, np.zeros(STATE_SIZE), np.zeros(4), np.zeros((10, 35)), contact, params, np.zeros(0), np.zeros(0),
         np.zeros(1), slots, slots)()


if numba is not None:
    # Cached on disk for the installed package only: a copy extracted to a fresh folder
    # would only litter the cache.
    _cache = __name__ == "vehicle_models.compiled"
    _hertz, _residual, _dot, _solve = (numba.njit(f, cache=_cache) for f in (_hertz, _residual, _dot, _solve))
    newton = _newton = numba.njit(_newton, cache=_cache)
    _advance = numba.njit(_advance, cache=_cache)
    travel = numba.njit(_travel, cache=_cache)
    travel_into = numba.njit(_travel_into, cache=_cache)
else:
    newton = travel = travel_into = None
