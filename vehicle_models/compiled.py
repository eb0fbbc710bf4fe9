"""The vehicle's step, as loops a compiler can take: the Newton iteration of the contact
solve and the whole Newmark step around it.

The same arithmetic as :func:`vehicle_models.dynamics.solve_contact` (which documents
the method: Newton on the compressions, a backtracking line search, the same convergence
test) and :meth:`vehicle_models.dynamics.VehicleDynamics.step`.  Compiled with numba when
numba is installed; the tests hold it equal to the numpy code.  Without numba `newton`
and `advance` are None and the numpy code runs.
"""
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


def warm_up() -> None:
    """Compile the step, or load it from numba's cache, on a free wheelset-like system of
    the right kinds and shapes: the first step of a run then costs what the others do."""
    if advance is None:
        return
    n, w = 10, 4
    coupling = np.eye(w) * 1e-9
    advance(np.zeros(n), np.zeros(n), np.zeros(n), np.full(w, 1e5), np.zeros(w), np.zeros(w), np.zeros((n, 3 * n)),
            np.zeros(n), np.zeros((n, w)), coupling.copy(), coupling, 1e-4, 9.4e10, 1.4e9, 1e-3, 20, 2.2e-16,
            np.empty((3, n)), np.empty((4, w)))


if numba is not None:
    # Cached on disk for the installed package only: a copy extracted to a fresh folder
    # would only litter the cache.
    _cache = __name__ == "vehicle_models.compiled"
    _hertz, _residual, _dot, _solve = (numba.njit(f, cache=_cache) for f in (_hertz, _residual, _dot, _solve))
    newton = _newton = numba.njit(_newton, cache=_cache)
    advance = numba.njit(_advance, cache=_cache)
else:
    newton = advance = None
