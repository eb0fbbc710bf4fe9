"""The track in the time domain: the plain convolution sum over moving forces (DESIGN 3).

With forces F_j held over each step [t_k, t_k + dt) at positions x_j(t_k) (zero-order
hold of both, the FMI input semantics), the response at receiver x at t_n is

    u(x, t_n) = sum_j sum_{k < n} h(x - x_j(t_k), x_j(t_k) mod d, n - k) F_j(t_k),

exact for the periodic track whatever the wheels' speed history, with h the
step-invariant kernel of :mod:`fmu_track.kernel`, interpolated linearly in the offset and
in the source position within the bay.

The sum has two implementations of the same arithmetic: a compiled loop (numba, when it
is installed) and vectorised numpy, which the tests hold equal to rounding.  The module
imports nothing else from the package: the track FMU carries it alone, with the kernel
tables (any object with the attributes of :class:`fmu_track.kernel.Kernel`).
"""
import numpy as np

try:
    import numba
except ImportError:  # the FMU still runs, on the numpy sum
    numba = None


class Convolution:
    """Force history of a set of wheels and the track's response to it.

    `compiled` picks the implementation: None takes the compiled loop when numba is
    installed, False forces the numpy sum.

    >>> from fmu_track.kernel import build_kernel
    >>> from fmu_track.site import load_site
    >>> k = build_kernel(load_site("kingston-site1").track(), 5e-4, phases=4, reach=4.0)
    >>> c = Convolution(k, 1)
    >>> for n in range(k.lags):
    ...     c.push([1.0], [0.0])
    >>> bool(abs(c.response("displacement", [0.0])[0] / k.static[0, k.offsets.size // 2] - 1) < 1e-9)
    True
    """

    def __init__(self, kernel, n_sources: int, compiled: bool | None = None):
        if compiled and numba is None:
            raise ImportError("the compiled convolution needs numba (pip install numba)")
        self.kernel = kernel
        self.compiled = numba is not None if compiled is None else bool(compiled)
        names = list(kernel.tables)
        n_phase, n_offset, lags = kernel.tables[names[0]].shape
        self.lags = lags
        self.steps = 0
        # Tables stacked, with a zero offset row and a zero lag column appended: the numpy
        # sum reads them for offsets outside the table and lags beyond the kernel.
        self._index = {name: t for t, name in enumerate(names)}
        self._tables = np.zeros((len(names), n_phase, n_offset + 1, lags + 1))
        for t, name in enumerate(names):
            self._tables[t, :, :n_offset, :lags] = kernel.tables[name]
        # History per source, newest first from column `_head`: every value is written at
        # column c and c + lags, so the newest `lags` steps are always one contiguous slice.
        self._head = 0
        self._x = np.zeros((n_sources, 2 * lags))
        self._f = np.zeros((n_sources, 2 * lags))
        self._p = np.zeros((n_sources, 2 * lags), dtype=np.int64)
        self._w = np.zeros((n_sources, 2 * lags))
        self._sum = _sum_compiled if self.compiled else _sum_numpy
        self._lo, self._inv_step = float(kernel.offsets[0]), kernel.phases.size / kernel.spacing
        self._wanted = {}  # (table, steps ahead) lists seen, as the loops' index arrays

    def clear(self) -> None:
        """Forget every force recorded."""
        self.steps = 0
        for buffer in (self._x, self._f, self._p, self._w):
            buffer[:] = 0

    def push(self, forces, positions) -> None:
        """Record the forces (N, downward) held over the coming step at `positions` (m)."""
        x = np.asarray(positions, float)
        h = self._head = (self._head - 1) % self.lags
        p, w = self._phase(x)
        for buffer, value in ((self._x, x), (self._f, forces), (self._p, p), (self._w, w)):
            buffer[:, h] = value
            buffer[:, h + self.lags] = value
        self.steps += 1

    def response(self, name: str, receivers, ahead: int = 0) -> np.ndarray:
        """The `name` response at `receivers` (m) at the end of the newest step, or `ahead`
        steps later from the forces recorded so far only (the free response)."""
        return self.responses(receivers, [(name, ahead)])[0]

    def responses(self, receivers, wanted) -> list[np.ndarray]:
        """Several responses at the same receivers, sharing the interpolation weights;
        `wanted` lists (table name, steps ahead) pairs."""
        x = np.atleast_1d(np.asarray(receivers, float))
        rows = min(self.steps, self.lags)
        out = np.zeros((len(wanted), x.size))
        if rows > 0:
            self._call(x, self._x, self._f, self._p, self._w, self._head, rows, wanted, out)
        return list(out)

    def newest(self, name: str, receivers) -> np.ndarray:
        """The `name` response at `receivers` at the end of the newest step to that step's
        forces alone: what the newest push added to a free response computed before it."""
        x = np.atleast_1d(np.asarray(receivers, float))
        out = np.zeros((1, x.size))
        if self.steps > 0:
            self._call(x, self._x, self._f, self._p, self._w, self._head, 1, [(name, 0)], out)
        return out[0]

    def one_step_compliance(self, receivers, sources) -> np.ndarray:
        """Rail displacement at `receivers` at the end of one step per newton held over it at
        each of `sources` (m/N, shape (n_receivers, n_sources)): the instantaneous compliance
        between wheels, at their places in the bay."""
        x = np.atleast_1d(np.asarray(receivers, float))
        src = np.atleast_1d(np.asarray(sources, float))
        p, w = self._phase(src)
        out = np.empty((x.size, src.size))
        unit = np.ones((1, 1))
        for j in range(src.size):
            column = np.zeros((1, x.size))
            self._call(x, np.full((1, 1), src[j]), unit, np.full((1, 1), p[j]), np.full((1, 1), w[j]), 0, 1,
                       [("displacement", 0)], column)
            out[:, j] = column[0]
        return out

    def _call(self, x, hx, hf, hp, hw, head, rows, wanted, out) -> None:
        key = tuple(wanted)
        if key not in self._wanted:
            ahead = np.array([a for _, a in wanted], dtype=np.int64)
            if np.any(ahead < 0):
                raise ValueError(f"steps ahead {ahead.tolist()}: must be >= 0")
            self._wanted[key] = np.array([self._index[name] for name, _ in wanted], dtype=np.int64), ahead
        which, ahead = self._wanted[key]
        self._sum(self._tables, which, ahead, x, hx, hf, hp, hw, head, rows, self._lo, self._inv_step, out)

    def _phase(self, x: np.ndarray):
        k = self.kernel
        s = np.mod(x, k.spacing) / (k.spacing / k.phases.size)
        i = np.floor(s).astype(np.int64)
        return i % k.phases.size, s - i


def held_force_response(kernel, position, forces, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Rail displacement under each wheel at the end of each of `steps` steps, the wheels
    at position(t) (m, an array per time) and their constant forces (N) held at each
    step's mid-point position: the plain time-domain answer for loads moving along any
    speed history.  Returns the times (s) and the displacements (steps, wheels)."""
    conv = Convolution(kernel, len(forces))
    out = np.empty((steps, len(forces)))
    for n in range(steps):
        conv.push(forces, position((n + 0.5) * kernel.dt))
        out[n] = conv.response("displacement", position((n + 1) * kernel.dt))
    return (np.arange(steps) + 1) * kernel.dt, out


def _sum_numpy(tables, which, ahead, x, hx, hf, hp, hw, head, rows, lo, inv_step, out) -> None:
    """out[q] += the convolution sum of table which[q], ahead[q] steps ahead, at receivers x,
    from the newest `rows` steps of the history columns head .. head + rows."""
    n_table, n_phase, n_offset1, lags1 = tables.shape
    n_offset = n_offset1 - 1
    cols = slice(head, head + rows)
    positions = hx[:, cols]  # (sources, rows)
    # Only receiver-source pairs whose offsets ever fall inside the kernel's reach are
    # summed: along a long train most wheels are too far apart to feel each other.
    hi = lo + (n_offset - 1) / inv_step
    near = (x[:, None] - positions.max(axis=1)[None, :] <= hi) & (x[:, None] - positions.min(axis=1)[None, :] >= lo)
    r, j = np.nonzero(near)
    if r.size == 0:
        return
    s = (x[r][:, None] - positions[j] - lo) * inv_step  # (pairs, rows)
    i = np.floor(s).astype(np.int64)
    w = s - i
    outside = (i < 0) | (i >= n_offset - 1)
    i = np.where(outside, n_offset, i)
    i1 = np.where(outside, n_offset, i + 1)
    st, sp, so = tables.strides[0] // 8, tables.strides[1] // 8, tables.strides[2] // 8
    flat = tables.reshape(-1)
    phase = hp[j, cols]
    p0 = phase * sp
    p1 = ((phase + 1) % n_phase) * sp
    wp = hw[j, cols]
    lag = np.arange(rows)[None, :]
    force = hf[j, cols]
    corners = [(p0 + i * so + lag, (1 - wp) * (1 - w) * force), (p0 + i1 * so + lag, (1 - wp) * w * force),
               (p1 + i * so + lag, wp * (1 - w) * force), (p1 + i1 * so + lag, wp * w * force)]
    for q in range(which.size):
        # Lags beyond the kernel read the zero column at index `lags`.
        shift = np.minimum(ahead[q], lags1 - 1 - lag) + which[q] * st
        per_pair = sum((flat[index + shift] * weight).sum(axis=1) for index, weight in corners)
        out[q] += np.bincount(r, weights=per_pair, minlength=x.size)


def _sum_loop(tables, which, ahead, x, hx, hf, hp, hw, head, rows, lo, inv_step, out) -> None:
    """The same sum as :func:`_sum_numpy`, as loops for the compiler."""
    n_phase, n_offset1, lags1 = tables.shape[1], tables.shape[2], tables.shape[3]
    last = n_offset1 - 3  # the highest cell start, offsets[last] .. offsets[last + 1] (one row is padding)
    for j in range(hx.shape[0]):
        # One source's history as contiguous 1-D views: the compiler then streams them.
        X, F = hx[j, head:head + rows], hf[j, head:head + rows]
        P, W = hp[j, head:head + rows], hw[j, head:head + rows]
        xmin, xmax = X.min(), X.max()
        for r in range(x.size):
            xr = (x[r] - lo) * inv_step
            if xr - xmax * inv_step > last + 1 or xr - xmin * inv_step < 0.0:
                continue  # this pair never comes within the kernel's reach
            for q in range(which.size):
                t = tables[which[q]]
                a = ahead[q]
                total = 0.0
                for m in range(min(rows, lags1 - 1 - a)):  # lags beyond the kernel add nothing
                    s = xr - X[m] * inv_step
                    if s < 0.0 or s >= last + 1:
                        continue
                    i = int(s)
                    w = s - i
                    p0 = P[m]
                    p1 = p0 + 1 if p0 + 1 < n_phase else 0
                    wp, f = W[m], F[m]
                    c01 = (1.0 - wp) * w * f
                    c11 = wp * w * f
                    lag = m + a
                    total += (((1.0 - wp) * f - c01) * t[p0, i, lag] + c01 * t[p0, i + 1, lag]
                              + (wp * f - c11) * t[p1, i, lag] + c11 * t[p1, i + 1, lag])
                out[q, r] += total


# Reassociation lets the compiler keep the sums in registers.  The compiled loop is cached
# on disk for the installed package only: a copy extracted to a fresh folder would only
# litter the cache.
_sum_compiled = None if numba is None else numba.njit(
    _sum_loop, boundscheck=False, nogil=True, fastmath={"reassoc", "contract"},
    cache=__name__ == "fmu_track.convolution")
