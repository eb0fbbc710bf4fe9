"""The track in the time domain: the plain convolution sum over moving forces (DESIGN 3).

With forces F_j held over each step [t_k, t_k + dt) at positions x_j(t_k) (zero-order
hold of both, the FMI input semantics), the response at receiver x at t_n is

    u(x, t_n) = sum_j sum_{k < n} h(x - x_j(t_k), x_j(t_k) mod d, n - k) F_j(t_k),

exact for the periodic track whatever the wheels' speed history, with h the
step-invariant kernel of :mod:`fmu_track.kernel`, interpolated linearly in the offset and
in the source position within the bay.

The sum has two implementations of the same arithmetic: a compiled loop (numba, when it
is installed) and vectorised numpy, which the tests hold equal to rounding.  The compiled
sum also has a multirate tail (see MULTIRATE_TOLERANCE below): late lags summed over
blocks of steps, exact for a wheel at rest under a force changing linearly over a block,
and held by the tests to the plain sum for moving wheels under forces that do not.  The
module imports nothing else from the package: the track FMU carries it alone, with the
kernel tables (any object with the attributes of
:class:`fmu_track.kernel.Kernel`).
"""
import functools
import math
import os
import threading
import weakref

import numpy as np

try:
    import numba
except ImportError:  # the FMU still runs, on the numpy sum
    numba = None
else:
    from numba import types
    from numba.extending import intrinsic
_unsigned = int if numba is None else numba.uint64


# Wheel positions (m) this close to where the free response was computed count as the
# same: a nanometre moves the kernel interpolation by about 1e-8 of a table cell.
SAME_POSITION = 1e-9
# The responses of a support to forces on the rail (the kernels' support tables).
SUPPORT_TABLES = ("sleeper_displacement", "sleeper_acceleration", "subgrade_force")
# The worker thread that sums ahead (see Convolution.advancer) shares its sum in chunks
# with the track's step, which takes what the worker has not begun when it comes for the
# sum: control[NEXT] is the next chunk to take, control[DONE] the chunks finished,
# control[CHUNKS] how many there are, control[VALID] whether the last sum is still valid,
# control[AHEAD] counts the steps that took it, control[TAKEN] the chunks the step took,
# and control[STOP] ends the worker.
NEXT, DONE, CHUNKS, VALID, AHEAD, TAKEN, STOP = range(7)
# Turns a waiting thread spins before it yields the processor, and yields before it sleeps
# (100 us a time): a co-simulation step comes every 20 to 200 us.
SPINS, YIELDS = 1 << 14, 1 << 12
WORKER_NAME = "track-sum-ahead"


class Convolution:
    """Force history of a set of wheels and the track's response to it.

    `compiled` picks the implementation: None takes the compiled loop when numba is
    installed, False forces the numpy sum.  `plan`: the multirate levels and the tables
    they serve as :func:`multirate_plan` gives them for this kernel (the track FMU ships
    them); None works them out.

    >>> from fmu_track.kernel import build_kernel
    >>> from fmu_track.site import load_site
    >>> k = build_kernel(load_site("kingston-site1").track(), 5e-4, phases=4, reach=4.0)
    >>> c = Convolution(k, 1)
    >>> for n in range(k.lags):
    ...     c.push([1.0], [0.0])
    >>> bool(abs(c.response("displacement", [0.0])[0] / k.static[0, k.offsets.size // 2] - 1) < 1e-9)
    True
    """

    def __init__(self, kernel, n_sources: int, compiled: bool | None = None, multirate: bool | None = None,
                 plan: dict | None = None, receivers: int | None = None):
        if compiled and numba is None:
            raise ImportError("the compiled convolution needs numba (pip install numba)")
        self.kernel = kernel
        self.compiled = numba is not None if compiled is None else bool(compiled)
        self.multirate = self.compiled if multirate is None else bool(multirate)
        if self.multirate and not self.compiled:
            raise ValueError("the multirate tail runs in the compiled sum only (compiled=True, with numba)")
        names = list(kernel.tables)
        n_phase, n_offset, lags = kernel.tables[names[0]].shape
        self.lags = lags
        self._state = np.zeros(2, dtype=np.int64)  # the history's head column and the steps recorded
        # Tables stacked, with a zero offset row and a zero lag column appended: the numpy
        # sum reads them for offsets outside the table and lags beyond the kernel.
        self._index = {name: t for t, name in enumerate(names)}
        self._tables = np.zeros((len(names), n_phase, n_offset + 1, lags + 1))
        for t, name in enumerate(names):
            self._tables[t, :, :n_offset, :lags] = kernel.tables[name]
        # History per source, newest first from column `_head`: every value is written at
        # column c and c + lags, so the newest `lags` steps are always one contiguous slice.
        # What the sums need of a step is kept, not the step itself (see _entries).
        self._hv = np.zeros((3, n_sources, 2 * lags))
        self._hp = np.zeros((2, n_sources, 2 * lags), dtype=np.int64)
        self._sum = _sum_compiled if self.compiled else _sum_numpy
        self._lo, self._inv_step = float(kernel.offsets[0]), kernel.phases.size / kernel.spacing
        self._wanted = {}  # (table, steps ahead) lists seen, as the loops' index arrays
        # State of advance(): the last two positions, and whether (flag, then where) the
        # last free displacement was computed, and its value.  advance() answers at the
        # first `receivers` sources only (the wheels; fixed sources need no answer).
        self._receivers = n_sources if receivers is None else int(receivers)
        if not 0 < self._receivers <= n_sources:
            raise ValueError(f"receivers = {receivers!r}: must be 1 .. {n_sources}, the sources")
        self._past = np.zeros((2, self._receivers))
        self._free_state = np.zeros(1 + self._receivers)
        self._free = np.zeros(self._receivers)
        self._bound = None  # advance()'s own advancer, on arrays it copies the inputs into
        # The worker's sum for the coming step's free displacement (without that step's
        # forces), and where it was taken; see advancer(ahead_thread=True).
        self._control = np.zeros(7, dtype=np.int64)
        self._pre_at, self._pre = np.zeros(self._receivers), np.zeros(self._receivers)
        self._worker = None
        if self.multirate:
            plan = multirate_plan(kernel) if plan is None else _checked_plan(plan, names, lags)
        else:
            plan = {"levels": [], "tables": []}
        levels = [tuple(level) for level in plan["levels"]]
        # The fastest wheel (m/s) the levels keep their error bound for; any speed without them.
        self.top_speed = float(plan.get("top_speed", MULTIRATE_TOP_SPEED)) if levels else math.inf
        self._tail_tables = {self._index[name] for name in plan["tables"]}
        self._tail = _Tail(self._tables, levels, n_sources, sorted(self._tail_tables))
        self.levels = levels
        self._no_levels = np.zeros((6, 0), dtype=np.int64)
        shown = self._index.get("displacement")  # the fixed-force kernels of defects have none
        self._advance_levels = self._tail.levels if shown in self._tail_tables else self._no_levels
        # The worker's sum in chunks (see _sum_chunks): each source's full-rate lags, then
        # each source's levels; the step's share of them, and its scratch.
        chunks = n_sources * (2 if self._advance_levels.shape[1] else 1)
        self._control[[NEXT, DONE, CHUNKS]] = chunks  # none to take
        self._partial = np.zeros((chunks, self._receivers))
        self._work, self._slots = np.zeros((4, self._receivers)), np.zeros(4, dtype=np.int64)

    @property
    def steps(self) -> int:
        """Steps recorded."""
        return int(self._state[1])

    @property
    def _head(self) -> int:
        return int(self._state[0])

    def clear(self) -> None:
        """Forget every force recorded."""
        self._quiet()
        self._control[[AHEAD, TAKEN]] = 0
        self._state[1] = 0
        for buffer in (self._hv, self._hp, self._past, self._free_state):
            buffer[:] = 0
        self._tail.clear()

    def push(self, forces, positions) -> None:
        """Record the forces (N, downward) held over the coming step at `positions` (m)."""
        self._quiet()
        x, f = np.asarray(positions, float), np.asarray(forces, float)
        h = self._state[0] = (self._head - 1) % self.lags
        values, phases = self._entries(x, f)
        for c in (h, h + self.lags):
            self._hv[:, :, c] = values
            self._hp[:, :, c] = phases
        self._state[1] += 1
        if self._tail.start.size:
            t = self._tail
            _push_compiled(x, f, self.steps, t.levels, t.head, t.sums, t.v, t.p, self.kernel.spacing,
                           self.kernel.phases.size, self._inv_step)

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
            self._call(x, self._hv, self._hp, self._head, rows, wanted, out, tail=True)
        return list(out)

    def newest(self, name: str, receivers) -> np.ndarray:
        """The `name` response at `receivers` at the end of the newest step to that step's
        forces alone: what the newest push added to a free response computed before it."""
        x = np.atleast_1d(np.asarray(receivers, float))
        out = np.zeros((1, x.size))
        if self.steps > 0:
            self._call(x, self._hv, self._hp, self._head, 1, [(name, 0)], out)
        return out[0]

    def start(self, before, positions, displacement, free) -> None:
        """Begin a run of :meth:`advance`: the wheels were at `before` (m, shape (2, n), the
        older first) in the two steps before `positions`; writes the displacement and the
        free displacement there as :meth:`advance` does, without recording a force."""
        self._quiet()
        self._past[:] = np.asarray(before, float)[:, :self._receivers]
        self._free_state[0] = 0.0
        self._respond(np.asarray(positions, float)[:self._receivers], displacement, free)

    def advance(self, forces, positions, displacement, free) -> None:
        """The track's half of a Gauss-Seidel step, the vehicle first: record `forces` (N)
        held over the coming step at `positions` (m); write into `displacement` the rail
        displacement at `positions` at the end of the step, and into `free` the free
        displacement (earlier forces only) at the end of the next step, where the wheels
        will be, extrapolated from their last three positions (exact for constant
        acceleration).  When the wheels are where the last free displacement was computed,
        the displacement is that plus what the newest forces added: one full sum a step.
        With fewer receivers than sources, both answer at the first `receivers` positions."""
        self._quiet()
        if self.compiled:
            if self._bound is None:
                n, m = self._hv.shape[1], self._free.size
                self._bound_arrays = [np.zeros(n), np.zeros(n), np.zeros(m), np.zeros(m)]
                self._bound = self.advancer(*self._bound_arrays)
            f, x, u, ahead = self._bound_arrays
            f[:], x[:] = forces, positions
            if not self._bound():
                raise ValueError(f"advance: forces {f.tolist()} N and positions {x.tolist()} m must be finite")
            displacement[:], free[:] = u, ahead
            return
        f, x = np.asarray(forces, float), np.asarray(positions, float)
        if not (np.all(np.isfinite(f)) and np.all(np.isfinite(x))):
            raise ValueError(f"advance: forces {f.tolist()} N and positions {x.tolist()} m must be finite")
        self.push(f, x)
        self._respond(x[:self._receivers], displacement, free)

    def advancer(self, forces, positions, displacement, free, start: float = -math.inf, end: float = math.inf,
                 top_speed: float = math.inf, ahead_thread: bool = False):
        """advance(forces, positions, displacement, free) as a function of no arguments on
        these very arrays (float, one value per source for the forces and positions and one
        per receiver for the two outputs, read and written in place at every call), for a
        caller that keeps its inputs and outputs in place, as the track FMU does: one
        compiled call a step.  It returns False and does nothing if a force is not finite, a
        position not within [start, end] m, or a receiver moved faster than `top_speed`
        (m/s) since the last step; the caller says which.

        `ahead_thread`: the long sum of each step, the free displacement's part from the
        forces before the step, is taken on a worker thread while the caller (the master,
        the vehicle) gets on with its part of the step, where the wheels will be if they
        keep their acceleration; a step whose wheels went elsewhere sums in the call.  The
        outputs are the same to rounding (the newest forces are added on their own); the
        thread waits on the processor it is given (see worker_default), and close() ends it."""
        arrays = (forces, positions, displacement, free)
        sizes = (self._hv.shape[1],) * 2 + (self._free.size,) * 2
        if not self.compiled or not all(type(a) is np.ndarray and a.dtype == float and a.shape == (size,)
                                        and a.flags.c_contiguous for a, size in zip(arrays, sizes)):
            raise ValueError(f"advancer: compiled sums and C-ordered float arrays of {sizes[0]} forces and "
                             f"positions and {sizes[2]} displacements")
        if ahead_thread and not WORKER_AVAILABLE:
            raise ValueError("advancer: a worker thread needs the compiled sums on a POSIX system")
        t = self._tail
        bounds = np.array([start, end, top_speed * self.kernel.dt], float)
        if ahead_thread and self._worker is None:
            self._start_worker()
        control = self._control if ahead_thread else np.zeros(0, dtype=np.int64)
        return _bind_compiled(
            _advance_compiled, self._tables, self._index["displacement"], forces, positions, self._hv, self._hp,
            self._state, self._lo, self._inv_step, self.kernel.spacing, self._past, self._free_state, self._free,
            SAME_POSITION, displacement, free, bounds, t.tables, t.levels, self._advance_levels, t.head, t.sums, t.v,
            t.p, control, self._pre_at, self._pre, self._partial, self._work, self._slots)

    def _start_worker(self) -> None:
        t = self._tail
        self._control[STOP] = 0
        args = (self._control, self._tables, t.tables, self._index["displacement"], self._hv, self._hp,
                self._state, self._advance_levels, t.head, t.v, t.p, self._lo, self._inv_step, self._pre_at,
                self._partial)
        thread = threading.Thread(target=_ahead_compiled, args=args, name=WORKER_NAME, daemon=True)
        thread.start()
        # The thread holds the arrays only, so the convolution can be collected, which ends it.
        self._worker = weakref.finalize(self, _end_worker, self._control, thread)

    @property
    def threaded(self) -> bool:
        """Whether a worker thread of this convolution is running."""
        return self._worker is not None

    @property
    def steps_ahead(self) -> int:
        """Steps whose free displacement came from the worker's sum."""
        return int(self._control[AHEAD])

    @property
    def chunks_taken(self) -> int:
        """Chunks of the worker's sums that the steps took themselves, finding them not begun."""
        return int(self._control[TAKEN])

    def close(self) -> None:
        """End the worker thread of an advancer(ahead_thread=True), if there is one; a later
        such advancer starts another."""
        if self._worker is not None:
            self._worker()
            self._worker = None
            self._control[VALID] = 0

    def _quiet(self) -> None:
        """Before the history changes outside a threaded step: the worker's sum finished
        and no longer valid."""
        if self._worker is not None:
            _wait_compiled(self._control)
        self._control[VALID] = 0

    def _respond(self, x, displacement, free) -> None:
        ahead_at = 3 * x - 3 * self._past[1] + self._past[0]
        if self._free_state[0] and np.all(np.abs(x - self._free_state[1:]) <= SAME_POSITION):
            displacement[:] = self._free + self.newest("displacement", self._free_state[1:])
        else:
            displacement[:] = self.response("displacement", x)
        self._free[:] = self.response("displacement", ahead_at, ahead=1)
        free[:] = self._free
        self._past[0], self._past[1] = self._past[1], x
        self._free_state[0], self._free_state[1:] = 1.0, ahead_at

    def one_step_compliance(self, receivers, sources) -> np.ndarray:
        """Rail displacement at `receivers` at the end of one step per newton held over it at
        each of `sources` (m/N, shape (n_receivers, n_sources)): the instantaneous compliance
        between wheels, at their places in the bay."""
        src = np.atleast_1d(np.asarray(sources, float))
        return np.stack([self.one_step(receivers, [1.0], src[j:j + 1]) for j in range(src.size)], axis=1)

    def one_step(self, receivers, forces, sources, later: int = 0, name: str = "displacement") -> np.ndarray:
        """The `name` response (rail displacement, m) at `receivers` at the end of one step of
        `forces` (N) held over it at `sources` (m), or `later` steps after, the history aside."""
        x = np.atleast_1d(np.asarray(receivers, float))
        values, phases = self._entries(np.atleast_1d(np.asarray(sources, float)), np.asarray(forces, float))
        out = np.zeros((1, x.size))
        self._call(x, np.ascontiguousarray(values[:, :, None]), np.ascontiguousarray(phases[:, :, None]), 0, 1,
                   [(name, later)], out)
        return out[0]

    def _call(self, x, hv, hp, head, rows, wanted, out, tail: bool = False) -> None:
        key = (tuple(wanted), tail)
        if key not in self._wanted:
            ahead = np.array([a for _, a in wanted], dtype=np.int64)
            if np.any(ahead < 0):
                raise ValueError(f"steps ahead {ahead.tolist()}: must be >= 0")
            which = np.array([self._index[name] for name, _ in wanted], dtype=np.int64)
            # Further ahead than the full-rate lags, the levels' tables do not reach: plain sum.
            on = np.array([tail and int(w) in self._tail_tables and a <= self.levels[0][0]
                           for w, a in zip(which, ahead)], dtype=bool)
            self._wanted[key] = [(which[part], ahead[part], np.flatnonzero(part)) for part in (~on, on)]
        (which, ahead, rows_plain), (which_tail, ahead_tail, rows_tail) = self._wanted[key]
        if rows_plain.size == len(wanted):
            self._sum(self._tables, which, ahead, x, hv, hp, head, rows, self._lo, self._inv_step, out, 0, 1)
            return
        t = self._tail
        part = np.zeros((rows_tail.size, x.size))
        _multirate_compiled(self._tables, t.tables, which_tail, ahead_tail, x, hv, hp, head, self.steps, t.levels,
                            t.head, t.v, t.p, self._lo, self._inv_step, part)
        out[rows_tail] += part
        if rows_plain.size:
            part = np.zeros((rows_plain.size, x.size))
            self._sum(self._tables, which, ahead, x, hv, hp, head, rows, self._lo, self._inv_step, part, 0, 1)
            out[rows_plain] += part

    def _entries(self, x: np.ndarray, f: np.ndarray):
        """What the sums keep of forces f (N) at positions x (m): the position in table
        cells, the force split between the two source positions of the bay around x, and
        those two positions' rows; (3, n) values and (2, n) rows."""
        k = self.kernel
        n_phase = k.phases.size
        s = np.mod(x, k.spacing) / (k.spacing / n_phase)
        i = np.floor(s).astype(np.int64)
        w = s - i
        p0 = i % n_phase
        return np.stack([x * self._inv_step, (1 - w) * f, w * f]), np.stack([p0, (p0 + 1) % n_phase])


class WithDefects:
    """The convolution of a track with local defects: the periodic kernels carry the wheels
    and, at the defects, fixed forces that follow from the wheels' forces through the
    defects' own kernels (fmu_track.defects).  The same calls as Convolution, on the
    wheels alone.

    The free displacement (advance, and the displacement one or two steps ahead) includes
    the fixed forces of the steps to come as the forces so far make them; what the coming
    steps' wheel forces add to those within their step is left out (the defect's reaction
    within one step of a force that began in it, times the rail's one-step compliance: a
    second-order term of the instantaneous compliance)."""

    def __init__(self, kernel, defects, positions, n_wheels: int, compiled: bool | None = None,
                 plan: dict | None = None, multirate: bool | None = None, fixed_plan: dict | None = None):
        self.positions = np.asarray(positions, float)
        self.kernel, self.wheels = kernel, n_wheels
        # The fixed sources need no answer of their own: the wheels are the receivers.
        self.main = Convolution(kernel, n_wheels + self.positions.size, compiled, multirate, plan=plan,
                                receivers=n_wheels)
        # The defects' forces sum their late lags over blocks too, on levels of their own
        # (`fixed_plan`, defect_plan(defects) when not given).
        if self.main.multirate and fixed_plan is None:
            fixed_plan = defect_plan(defects)
        self.fixed = Convolution(defects, n_wheels, self.main.compiled, self.main.multirate, plan=fixed_plan)
        self.lags, self.levels, self.compiled = self.main.lags, self.main.levels, self.main.compiled
        self.top_speed = min(self.main.top_speed, self.fixed.top_speed)
        # Each defect's table is read at its own receiver only: one sum per defect, for this
        # step's fixed force and the next one's from the forces so far (rows of _fixed); the
        # one after (row 2) only when asked for, as a Jacobi master's track asks.
        self._calls = [([x], [(f"defect_{k}", 0), (f"defect_{k}", 1)]) for k, x in enumerate(self.positions)]
        self._later = [([x], [(f"defect_{k}", 2)]) for k, x in enumerate(self.positions)]
        self._fixed = np.zeros((3, self.positions.size))
        self._row_2 = False  # row 2 is that of the newest push
        self._u = np.zeros(n_wheels)
        self._ahead = np.zeros_like(self._u)
        # All sources' forces and positions, which advancer()'s main step reads.
        self._all = (np.zeros(self.main._hv.shape[1]), np.zeros(self.main._hv.shape[1]))
        # A defect's own sleeper has tables of its own (the periodic ones are the baseline chain's).
        self._own = {name for name in SUPPORT_TABLES if f"{name}_0" in defects.tables}

    @property
    def steps(self) -> int:
        return self.main.steps

    def clear(self) -> None:
        self.main.clear()
        self.fixed.clear()
        self._fixed[:] = 0.0
        self._row_2 = True

    @property
    def threaded(self) -> bool:
        return self.main.threaded

    def close(self) -> None:
        self.main.close()

    def advancer(self, forces, positions, displacement, free, start: float = -math.inf, end: float = math.inf,
                 top_speed: float = math.inf, ahead_thread: bool = False):
        """advance() as one compiled call on these arrays in place, as
        Convolution.advancer (the same refusals, and the worker thread for the main
        convolution's long sum): the fixed forces, the main step and what the next step's
        fixed forces add to the free displacement."""
        n = self.wheels
        for a in (forces, positions, displacement, free):
            if not (type(a) is np.ndarray and a.dtype == float and a.shape == (n,) and a.flags.c_contiguous):
                raise ValueError(f"advancer: C-ordered float arrays of {n} values")
        main = self.main.advancer(*self._all, self._u, self._ahead, start, end, top_speed, ahead_thread)
        f, t = self.fixed, self.fixed._tail
        tables = [f._index[f"defect_{k}"] for k in range(self.positions.size)]
        in_tail = np.array([bool(f.levels) and k in f._tail_tables for k in tables])
        fixed = (f._tables, t.tables, f._hv, f._hp, f._state, f._lo, f._inv_step, f.kernel.spacing, t.levels, t.head,
                 t.sums, t.v, t.p)
        m = self.main
        periodic = (m._tables, m._index["displacement"], m._lo, m._inv_step, m.kernel.spacing, m._free_state)
        bounds = np.array([start, end, top_speed * self.kernel.dt], float)  # as the main step's
        step = _bind_compiled(_defects_compiled, forces, positions, bounds, m._past, self.positions,
                              np.array(tables, dtype=np.int64), in_tail, self._fixed, fixed, *self._all,
                              self._u, self._ahead, main.args, periodic, displacement, free)

        def advance() -> bool:
            taken = step()
            if taken:
                self._row_2 = False
            return taken
        return advance

    def _forces(self, forces, positions):
        """Record the wheels' forces; all forces and positions of the coming step."""
        f, x = np.asarray(forces, float), np.asarray(positions, float)
        self.fixed.push(f, x)
        for k, call in enumerate(self._calls):
            self._fixed[:2, k] = [row[0] for row in self.fixed.responses(*call)]
        self._row_2 = False
        return np.concatenate([f, self._fixed[0]]), np.concatenate([x, self.positions])

    def fixed_forces(self, ahead: int = 0) -> np.ndarray:
        """The forces (N, downward, on the rail) at the defects over the newest step, or
        over the step `ahead` (1 or 2) steps later from the wheel forces so far."""
        return self._rows(ahead)[ahead].copy()

    def _rows(self, ahead: int) -> np.ndarray:
        if ahead == 2 and not self._row_2:
            self._fixed[2] = [self.fixed.responses(*call)[0][0] for call in self._later]
            self._row_2 = True
        return self._fixed

    def push(self, forces, positions) -> None:
        self.main.push(*self._forces(forces, positions))

    def responses(self, receivers, wanted) -> list[np.ndarray]:
        x = np.atleast_1d(np.asarray(receivers, float))
        out = self.main.responses(x, wanted)
        on = [(r, k) for r in range(x.size) for k in range(self.positions.size)
              if abs(x[r] - self.positions[k]) <= SAME_POSITION]
        for row, (name, ahead) in zip(out, wanted):
            if ahead > 2:
                raise ValueError(f"{name} {ahead} steps ahead: a track with defects gives responses two steps ahead "
                                 "at most")
            if ahead:
                row += self._coming(x, ahead, name)
            if name in SUPPORT_TABLES and on:
                if name not in self._own:
                    raise ValueError(f"{name} at a defect: its kernels were built without the support tables")
                for r, k in on:
                    row[r] = self.fixed.responses([self.positions[k]], [(f"{name}_{k}", ahead)])[0][0]
        return out

    def response(self, name: str, receivers, ahead: int = 0) -> np.ndarray:
        return self.responses(receivers, [(name, ahead)])[0]

    def one_step_compliance(self, receivers, sources) -> np.ndarray:
        """As Convolution.one_step_compliance: the defects' reaction within the step is
        left out (see the class)."""
        return self.main.one_step_compliance(receivers, sources)

    def _coming(self, receivers, ahead: int, name: str = "displacement") -> np.ndarray:
        """What the fixed forces of the next `ahead` steps, as the forces so far make them,
        add to the `name` response `ahead` steps on."""
        rows = self._rows(ahead)
        return sum(self.main.one_step(receivers, rows[s], self.positions, ahead - s, name) for s in range(1, ahead + 1))

    def start(self, before, positions, displacement, free) -> None:
        x = np.asarray(positions, float)
        fixed = np.broadcast_to(self.positions, (2, self.positions.size))
        self.main.start(np.concatenate([np.asarray(before, float), fixed], axis=1), np.concatenate([x, self.positions]),
                        self._u, self._ahead)
        self._finish(displacement, free)

    def advance(self, forces, positions, displacement, free) -> None:
        f, x = np.asarray(forces, float), np.asarray(positions, float)
        if not (np.all(np.isfinite(f)) and np.all(np.isfinite(x))):
            raise ValueError(f"advance: forces {f.tolist()} N and positions {x.tolist()} m must be finite")
        self.main.advance(*self._forces(f, x), self._u, self._ahead)
        self._finish(displacement, free)

    def _finish(self, displacement, free) -> None:
        displacement[:] = self._u
        # Where the main convolution put each wheel for the free displacement.
        free[:] = self._ahead + self._coming(self.main._free_state[1:], 1)


def _bind_compiled(compiled, *args):
    """functools.partial(compiled, *args) on the compiled function for these arguments'
    types: a call then skips the dispatcher's typing of every argument (a microsecond for
    the two dozen of a step, every step).  The arguments are arrays read and written in
    place, so their types never change."""
    return functools.partial(compiled.compile(tuple(numba.typeof(a) for a in args)), *args)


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


class _TinyKernel:
    """A kernel of the right kinds and shapes but small, for warm_up."""

    def __init__(self, lags: int = 256):
        self.dt, self.spacing = 1e-3, 1.0
        self.phases, self.offsets = np.arange(2) / 2, np.linspace(-2.0, 2.0, 9)
        decay = np.exp(-np.arange(lags) / 16.0)
        self.tables = {name: np.broadcast_to(decay, (2, 9, lags)).copy() for name in ("displacement", "velocity")}


class _TinyDefects:
    """Fixed-force kernels of the right kinds and shapes for _TinyKernel, for warm_up."""

    def __init__(self, lags: int = 256):
        self.dt, self.spacing = 1e-3, 0.5
        self.phases, self.offsets = np.zeros(1), np.linspace(-2.0, 2.0, 9)
        self.tables = {"defect_0": 0.01 * _TinyKernel(lags).tables["displacement"][:1]}


def warm_up(n_sources: int) -> None:
    """Compile the loops of the compiled sum, or load them from numba's cache, on a small
    kernel: the first step of a run then costs what the others do (compiling takes some
    seconds on a fresh install, which a master would otherwise count in its first steps)."""
    if numba is None:
        return
    conv = Convolution(_TinyKernel(), n_sources)
    x, f = np.linspace(0.0, 0.5, n_sources), np.ones(n_sources)
    u, free = np.zeros(n_sources), np.zeros(n_sources)
    conv.start(np.stack([x - 0.02, x - 0.01]), x, u, free)
    for n in range(conv.lags + 8):
        conv.advance(f, x + 0.01 * n, u, free)
    conv.responses(x, [("displacement", 0), ("velocity", 1)])
    conv.newest("displacement", x)
    conv.push(f, x)
    positions = np.zeros(n_sources)
    # The compiled steps of both kinds of track, with the worker thread and without.
    threads = (False, True) if WORKER_AVAILABLE else (False,)
    for conv in (Convolution(_TinyKernel(), n_sources), WithDefects(_TinyKernel(), _TinyDefects(), [0.25], n_sources)):
        for threaded in threads:
            step = conv.advancer(f, positions, u, free, ahead_thread=threaded)
            conv.start(np.stack([x - 0.02, x - 0.01]), x, u, free)
            for n in range(8):
                positions[:] = x + 0.01 * n
                step()
            conv.close()


def _sum_numpy(tables, which, ahead, x, hv, hp, head, rows, lo, inv_step, out, moment, stride) -> None:
    """out[q] += the convolution sum of table which[q], ahead[q] steps ahead, at receivers x,
    from the newest `rows` steps of the history columns head .. head + rows (hv: position
    in table cells and the force shares of the two source rows; hp: those rows).  Sums
    over blocks (`moment`) are the compiled sum's only."""
    if moment:
        raise ValueError("block sums run in the compiled sum only")
    n_table, n_phase, n_offset1, lags1 = tables.shape
    n_offset = n_offset1 - 1
    cols = slice(head, head + rows)
    cells = hv[0][:, cols]  # (sources, rows)
    # Only receiver-source pairs whose offsets ever fall inside the kernel's reach are
    # summed: along a long train most wheels are too far apart to feel each other.
    xr = (x - lo) * inv_step
    near = (xr[:, None] - cells.max(axis=1)[None, :] <= n_offset - 1) & (xr[:, None] - cells.min(axis=1)[None, :] >= 0)
    r, j = np.nonzero(near)
    if r.size == 0:
        return
    s = xr[r][:, None] - cells[j]  # (pairs, rows)
    i = np.floor(s).astype(np.int64)
    w = s - i
    outside = (i < 0) | (i >= n_offset - 1)
    i = np.where(outside, n_offset, i)
    i1 = np.where(outside, n_offset, i + 1)
    st, sp, so = tables.strides[0] // 8, tables.strides[1] // 8, tables.strides[2] // 8
    flat = tables.reshape(-1)
    p0, p1 = hp[0][j, cols] * sp, hp[1][j, cols] * sp
    fa, fb = hv[1][j, cols], hv[2][j, cols]
    lag = np.arange(rows)[None, :]
    corners = [(p0 + i * so + lag, fa * (1 - w)), (p0 + i1 * so + lag, fa * w),
               (p1 + i * so + lag, fb * (1 - w)), (p1 + i1 * so + lag, fb * w)]
    for q in range(which.size):
        # Lags beyond the kernel read the zero column at index `lags`.
        shift = np.minimum(ahead[q], lags1 - 1 - lag) + which[q] * st
        per_pair = sum((flat[index + shift] * weight).sum(axis=1) for index, weight in corners)
        out[q] += np.bincount(r, weights=per_pair, minlength=x.size)


def _sum_loop(tables, which, ahead, x, hv, hp, head, rows, lo, inv_step, out, moment, stride) -> None:
    """The same sum as :func:`_sum_numpy`, as loops for the compiler; with `moment` > 0 a
    sum over blocks (see _Tail), a block every `stride` columns: hv[3] and hv[4] are the
    shares of the forces' first moments, which take the block slopes `moment` columns on
    from the block means."""
    _sources_compiled(tables, which, ahead, x, hv, hp, head, rows, lo, inv_step, out, moment, stride, 0, hv.shape[1],
                      np.empty((4, x.size)))


def _sum_sources(tables, which, ahead, x, hv, hp, head, rows, lo, inv_step, out, moment, stride, j0, j1,
                 work) -> None:
    """_sum_loop over sources j0 .. j1 - 1 only, in the scratch `work` (4, receivers)."""
    n_phase, n_offset1, lags1 = tables.shape[1], tables.shape[2], tables.shape[3]
    last = n_offset1 - 3  # the highest cell start, offsets[last] .. offsets[last + 1] (one row is padding)
    top = float(last + 1)
    s1 = lags1
    s0 = n_offset1 * lags1
    # The table is read at unsigned indices: a signed one costs a test for negative
    # (Python's index from the end) at every read, a third of the loop's time.
    u1, um = _unsigned(s1), _unsigned(moment)
    flat = tables.reshape(-1)
    nr = x.size
    cells, near, total, at = work[0], work[1], work[2], work[3]  # at: receiver indices
    for r in range(nr):
        cells[r] = (x[r] - lo) * inv_step
    for j in range(j0, j1):
        # One source's history as contiguous 1-D views: the compiler then streams them.
        C, A, B = hv[0, j, head:head + rows], hv[1, j, head:head + rows], hv[2, j, head:head + rows]
        P0, P1 = hp[0, j, head:head + rows], hp[1, j, head:head + rows]
        low, high = C[0], C[0]
        for m in range(rows):
            low, high = min(low, C[m]), max(high, C[m])
        k = 0  # the receivers this source ever comes within the kernel's reach of
        inside = True  # and whether it stays within reach of all of them throughout
        for r in range(nr):
            if not (cells[r] - high > top or cells[r] - low < 0.0):
                at[k], near[k] = r, cells[r]
                k += 1
                inside = inside and cells[r] - high >= 0.0 and cells[r] - low < top
        if k == 0:
            continue
        for q in range(which.size):
            a = ahead[q]
            base = which[q] * n_phase * s0 + a
            for e in range(k):
                total[e] = 0.0
            # A lag's history values serve every receiver near (the inner loop); two loops,
            # not a test in one: the full-rate loop is the hot one.
            if moment == 0:
                for m in range(min(rows, lags1 - 1 - a)):  # lags beyond the kernel add nothing
                    c, fa, fb = C[m], A[m], B[m]
                    r0, r1 = base + P0[m] * s0 + m, base + P1[m] * s0 + m
                    for e in range(k):
                        s = near[e] - c
                        if not inside and (s < 0.0 or s >= top):
                            continue
                        i = int(s)
                        w = s - i
                        b0, b1 = _unsigned(r0 + i * s1), _unsigned(r1 + i * s1)
                        t0, t1 = flat[b0], flat[b1]
                        total[e] += fa * (t0 + w * (flat[b0 + u1] - t0)) + fb * (t1 + w * (flat[b1 + u1] - t1))
            else:
                for m in range(min(rows, (lags1 - 2 - a) // stride + 1)):
                    c, fa, fb, ga, gb = C[m], A[m], B[m], hv[3, j, head + m], hv[4, j, head + m]
                    r0, r1 = base + P0[m] * s0 + m * stride, base + P1[m] * s0 + m * stride
                    for e in range(k):
                        s = near[e] - c
                        if not inside and (s < 0.0 or s >= top):
                            continue
                        i = int(s)
                        total[e] += _block_term(flat, _unsigned(r0 + i * s1), _unsigned(r1 + i * s1), u1, um, s - i,
                                                fa, fb, ga, gb)
            for e in range(k):
                out[q, int(at[e])] += total[e]


def _block_term(flat, b0, b1, s1, moment, w, fa, fb, ga, gb) -> float:
    """A block's term: the block means at the cells from b0 and b1 (the two source rows)
    with the force shares fa, fb, and the block slopes `moment` columns on with the shares
    ga, gb of the forces' first moment in time (indices unsigned, see _sum_loop)."""
    t0, t1 = flat[b0], flat[b1]
    e0, e1 = flat[b0 + moment], flat[b1 + moment]
    return (fa * (t0 + w * (flat[b0 + s1] - t0)) + fb * (t1 + w * (flat[b1 + s1] - t1))
            + ga * (e0 + w * (flat[b0 + moment + s1] - e0)) + gb * (e1 + w * (flat[b1 + moment + s1] - e1)))


# --- the multirate tail ---------------------------------------------------------------
# Late in its memory a kernel changes slowly: there it is summed over blocks of B steps
# against the kernel's least-squares line over the block's lags (its mean and slope): the
# block's forces added, their first moment in time taken, and their position averaged.
# That is exact for a wheel at rest under a force changing linearly over the block.  A
# force that departs by at most dF from a line within each block misses at most dF times
# the kernel's absolute deviation from its block lines, summed over the blocks.  A moving
# wheel travels D cells a step within its block, which the block puts at its mean
# position: under a constant force F that misses, to second order, F times the block's
# sum of the kernel's first difference along the wheel's path times D (lag - the block's
# middle), plus its second difference times D^2 (lag - middle)^2 / 2; the level takes
# these sums' absolute values, block by block.  A level (start lag, B) is used only
# beyond the lag where these, summed over the rest of the kernel with D that of a wheel
# at the plan's top speed (MULTIRATE_TOP_SPEED unless the track FMU is built for another),
# are below MULTIRATE_TOLERANCE of the absolute sum of the kernel's strongest row: the
# error is then below that fraction of the response to a constant force of size dF (or F,
# for the travel).  The tests hold it to the plain sum.
MULTIRATE_TOLERANCE = 1e-3
MULTIRATE_TOP_SPEED = 100.0  # m/s; a faster wheel's error grows as the square of its speed
BLOCK_SIZES = (4, 8, 16, 32, 64)
# A block costs about this many full-rate terms: two table values per corner, not one.
BLOCK_COST = 1.5


def _along_path(table: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The first (central) and second differences of table (phases, offsets, lags) along a
    source's path: a cell on, the offset falls by one row and the place in the bay rises by
    one, wrapping into the next bay (zero beyond the offsets)."""
    ahead, behind = np.zeros_like(table), np.zeros_like(table)
    ahead[:, 1:] = np.roll(table, -1, axis=0)[:, :-1]
    behind[:, :-1] = np.roll(table, 1, axis=0)[:, 1:]
    return (ahead - behind) / 2, ahead - 2 * table + behind


def _tail_deviation(table: np.ndarray, size: int, travel: float = 0.0, path=None) -> np.ndarray:
    """For starts M = 0, size, 2 size, ..: the largest over the table's rows of the
    absolute deviation of its lags from their block lines (least squares over each block
    of `size` lags from M on; the last block zero-padded, as the kernel is zero beyond its
    lags), plus the travel's terms for `travel` cells a step (see above), relative to the
    largest absolute row sum.  `path`: _along_path(table), when the caller has it."""
    rows = table.reshape(-1, table.shape[-1])
    blocks = -(-rows.shape[1] // size)

    def in_blocks(a):
        padded = np.zeros((rows.shape[0], blocks * size))
        padded[:, :rows.shape[1]] = a.reshape(rows.shape)
        return padded.reshape(rows.shape[0], blocks, size)

    b = in_blocks(rows)
    u = np.arange(size) - (size - 1) / 2
    slope = (b * u).sum(axis=2, keepdims=True) / (u * u).sum()
    deviation = np.abs(b - b.mean(axis=2, keepdims=True) - slope * u).sum(axis=2)
    if travel:
        first, second = _along_path(table) if path is None else path
        deviation += np.abs(travel * (in_blocks(first) * u).sum(axis=2)
                            + travel ** 2 / 2 * (in_blocks(second) * u * u).sum(axis=2))
    reference = np.abs(rows).sum(axis=1).max()
    return np.cumsum(deviation[:, ::-1], axis=1)[:, ::-1].max(axis=0) / reference


def multirate_levels(tables: list, travel: float = 0.0, tolerance: float = MULTIRATE_TOLERANCE) -> list[tuple[int, int]]:
    """The levels (start lag index, block size) that sum each of `tables` (phases, offsets,
    lags; the same lags) at the least cost and keep their deviation from the block lines,
    with a source moving `travel` cells a step, below `tolerance`; [] when no level pays."""
    lags = tables[0].shape[-1]
    candidates = []
    paths = [_along_path(t) if travel else None for t in tables]  # once for every block size: soil kernels are large
    for size in BLOCK_SIZES:
        if 4 * size > lags:
            break
        deviation = np.max([_tail_deviation(t, size, travel, p) for t, p in zip(tables, paths)], axis=0)
        below = np.flatnonzero(deviation <= tolerance)
        if below.size:
            start = max(int(below[0]) * size, size)
            if _level_fits(start, size, lags):
                candidates.append((start, size))
    best, best_terms = [], lags
    for mask in range(1, 2 ** len(candidates)):
        chosen = [c for i, c in enumerate(candidates) if mask >> i & 1]
        if not all(_level_fits(*b, lags, a) for a, b in zip(chosen, chosen[1:])):
            continue
        ends = [c[0] for c in chosen[1:]] + [lags]
        terms = chosen[0][0] + BLOCK_COST * sum(-(-(end - start) // size) for (start, size), end in zip(chosen, ends))
        if terms < best_terms:
            best, best_terms = chosen, terms
    return best


def _level_fits(start: int, size: int, lags: int, earlier=None) -> bool:
    """The rules every level keeps: a block size of BLOCK_SIZES, a start at least a block
    in and two blocks before the kernel's end, and, after an `earlier` level, larger blocks
    starting at least a block of their own past its start."""
    return (size in BLOCK_SIZES and size <= start and start + 2 * size <= lags
            and (earlier is None or (size > earlier[1] and start >= earlier[0] + size)))


def multirate_plan(kernel, lead=("displacement",), top_speed: float = MULTIRATE_TOP_SPEED) -> dict:
    """The multirate levels of a kernel and the tables they serve: {"levels": [[start lag,
    block size], ..], "tables": [names], "top_speed": m/s}.  The levels come from the `lead`
    tables (the displacement, which every step sums; the defects' forces for fixed-force
    kernels) for wheels up to `top_speed`; a table they would sum less accurately is summed
    at full rate.  A lower top speed lets blocks start earlier where the wheels' travel
    within a block is what holds them back (soft ground's long kernels)."""
    if not (math.isfinite(top_speed) and top_speed > 0):
        raise ValueError(f"top_speed = {top_speed!r} m/s: must be a speed > 0")
    travel = top_speed * kernel.dt * kernel.phases.size / kernel.spacing  # cells a step
    levels = multirate_levels([kernel.tables[name] for name in lead], travel)
    # (The lead tables fit their own levels by construction.)
    tables = [name for name in kernel.tables if levels and (
        name in lead or _tail_fits(kernel.tables[name], levels, travel))]
    return {"levels": [[int(start), int(size)] for start, size in levels], "tables": tables,
            "top_speed": float(top_speed)}


def defect_plan(defects, top_speed: float = MULTIRATE_TOP_SPEED) -> dict:
    """multirate_plan of a track's fixed-force kernels (fmu_track.defects), the levels from
    every defect's force."""
    return multirate_plan(defects, [name for name in defects.tables if name.startswith("defect_")], top_speed)


def _checked_plan(plan, names, lags: int) -> dict:
    """A plan from elsewhere (a track FMU's configuration) checked against the kernel."""
    try:
        levels = [(int(start), int(size)) for start, size in plan["levels"]]
        tables = [str(name) for name in plan["tables"]]
        top_speed = float(plan.get("top_speed", MULTIRATE_TOP_SPEED))  # plans of earlier FMUs have none
    except (KeyError, TypeError, ValueError, AttributeError):
        raise ValueError(f"multirate plan {plan!r}: must be {{'levels': [[start lag, block size], ..], "
                         "'tables': [table names], 'top_speed': m/s}") from None
    if not (math.isfinite(top_speed) and top_speed > 0):
        raise ValueError(f"multirate plan: top_speed = {top_speed!r} m/s must be a speed > 0")
    for k, (start, size) in enumerate(levels):
        earlier = levels[k - 1] if k else None
        if not _level_fits(start, size, lags, earlier):
            raise ValueError(f"multirate plan: level {[start, size]} does not fit a kernel of {lags} lags after "
                             f"{list(earlier) if earlier else 'none'} (block sizes {BLOCK_SIZES}, each level a "
                             "block of its own past the one before, two blocks before the kernel's end)")
    unknown = sorted(set(tables) - set(names))
    if unknown or (levels and "displacement" in names and "displacement" not in tables):
        raise ValueError(f"multirate plan: tables {tables} must be among {names} and hold the displacement")
    return {"levels": levels, "tables": tables if levels else [], "top_speed": top_speed}


def _tail_fits(table: np.ndarray, levels, travel: float = 0.0, tolerance: float = MULTIRATE_TOLERANCE) -> bool:
    """Whether the levels chosen for another table keep this one's error as small."""
    path = _along_path(table) if travel else None
    return all(_tail_deviation(table, size, travel, path)[-(-start // size):].max(initial=0.0) <= tolerance
               for start, size in levels)


class _Tail:
    """The block tables and block histories of the multirate levels, flattened so one
    compiled loop serves them all: level l's block m of alignment r (its first lag
    start[l] + r + m size[l], m = 0 .. blocks[l] - 1, then a zero block) has its mean in
    column col[l] + 2 (m size[l] + r) of `tables` and its slope in the column after.  So the
    next step, one alignment on, reads beside this step's reads, four steps to a cache
    line: a moving wheel crosses table cells from block to block, so laying one step's
    blocks side by side instead gains little, and on soft ground's long kernels, whose
    tables do not stay in the caches, takes a third longer (docs/benchmarks.md).  A block's
    mean and slope come in one;
    its block history, newest first from column ring[l] + head[l], in `v` and `p` (kept
    as the step history is, each value written twice, with the shares of the force's
    first moment in time in v[3] and v[4])."""

    def __init__(self, stacked: np.ndarray, levels, n_sources: int, filled=()):
        lags = stacked.shape[-1] - 1
        self.start = np.array([s for s, _ in levels], dtype=np.int64).reshape(-1)
        self.size = np.array([b for _, b in levels], dtype=np.int64).reshape(-1)
        # A level's blocks reach a block of the next level past that level's start (for
        # responses at most start[0] steps ahead), the last level's to the kernel's end.
        ends = np.append(self.start[1:] + self.size[1:], lags)
        self.blocks = np.minimum(-(-(ends - self.start) // self.size) + 1, -(-(lags - self.start) // self.size))
        self.capacity = lags // self.size + 6
        widths = 2 * self.size * (self.blocks + 1)
        self.col = (np.cumsum(widths) - widths).astype(np.int64)
        self.ring = (np.cumsum(2 * self.capacity) - 2 * self.capacity).astype(np.int64)
        n_table, n_phase, n_offset1 = stacked.shape[:3]
        # One zero column at the end: lags past the last block read it.
        self.tables = np.zeros((n_table, n_phase, n_offset1, int(widths.sum()) + 1))
        for level, (start, size) in enumerate(levels):
            k = int(self.blocks[level])
            u = np.arange(1 + (k + 1) * size)
            centre, spread = (size - 1) / 2, size * (size * size - 1) / 12
            for t in filled:  # a table at a time: soil kernels are large
                # The mean and the slope over the `size` lags from every lag on (moving
                # windows, from running sums of h and u h); the block values of alignment r
                # are every size-th of them.
                padded = np.zeros(stacked.shape[1:3] + (u.size,))
                n = min(lags - start, (k + 1) * size)
                padded[..., 1:1 + n] = stacked[t, ..., start:start + n]
                r0, r1 = np.cumsum(padded, axis=-1), np.cumsum(padded * u, axis=-1)
                total = r0[..., size:] - r0[..., :-size]
                # the sum of (lag - the window's first lag) h:
                first = r1[..., size:] - r1[..., :-size] - u[1:1 + total.shape[-1]] * total
                c = int(self.col[level])
                for value, offset in ((total / size, 0), ((first - centre * total) / spread, 1)):
                    # the window from lag start + i in column col + 2 i (block m, alignment r
                    # at i = m size + r); the zero block after them stays zero
                    self.tables[t, ..., c + offset:c + offset + 2 * size * k:2] = value[..., :k * size]
        width = int((2 * self.capacity).sum())
        self.v = np.zeros((5, n_sources, width))
        self.p = np.zeros((2, n_sources, width), dtype=np.int64)
        self.head = np.zeros(self.start.size, dtype=np.int64)
        # The open blocks' sums of positions and forces, and forces times their place.
        self.sums = np.zeros((3, self.start.size, n_sources))
        self.levels = np.array([self.start, self.size, self.blocks, self.col, self.ring, self.capacity],
                               dtype=np.int64)

    def clear(self) -> None:
        for a in (self.v, self.p, self.head, self.sums):
            a[:] = 0


def _aligned(m, size, steps):
    """The first history index from m on (>= 0) where a block of `size` begins: blocks are
    aligned on the absolute step count, so (steps - index) is a multiple of size."""
    m = max(m, 0)
    return m + (steps - m) % size


def _entry(x, f, spacing, n_phase, inv_step, hv, hp, j, c) -> float:
    """Write into history column c of source j what the sums keep of force f at x (see
    Convolution._entries); returns the share of the second source row."""
    s = (x % spacing) / (spacing / n_phase)
    i = math.floor(s)
    w = s - i
    p0 = i % n_phase
    hv[0, j, c], hv[1, j, c], hv[2, j, c] = x * inv_step, (1.0 - w) * f, w * f
    hp[0, j, c], hp[1, j, c] = p0, (p0 + 1) % n_phase
    return w


def _push_blocks(x, f, steps, levels, head, sums, bv, bp, spacing, n_phase, inv_step) -> None:
    """Add the step just recorded (the `steps`-th) to each level's open block, and close
    the blocks it completes: their forces added, their first moment about the block's
    middle taken (in steps of lag, older is later), their positions averaged."""
    for level in range(levels.shape[1]):
        size, ring, capacity = levels[1, level], levels[4, level], levels[5, level]
        place = (steps - 1) % size  # 0 for the oldest step of the block
        for j in range(x.size):
            sums[0, level, j] += x[j]
            sums[1, level, j] += f[j]
            sums[2, level, j] += place * f[j]
        if steps % size == 0:
            h = (head[level] - 1) % capacity
            head[level] = h
            for j in range(x.size):
                moment = (size - 1) / 2 * sums[1, level, j] - sums[2, level, j]
                for c in (ring + h, ring + h + capacity):
                    w = _entry_compiled(sums[0, level, j] / size, sums[1, level, j], spacing, n_phase, inv_step, bv,
                                        bp, j, c)
                    bv[3, j, c], bv[4, j, c] = (1.0 - w) * moment, w * moment
                for k in range(3):
                    sums[k, level, j] = 0.0


def _sum_multirate(tables, coarse, which, ahead, x, hv, hp, head, steps, levels, bhead, bv, bp, lo, inv_step,
                   out) -> None:
    """out[q] += the sum of table which[q], ahead[q] steps ahead: the lags before the first
    level at full rate (_sum_loop on the step history), each level's lags over its blocks
    (_sum_loop on the block history and the block means)."""
    _part_compiled(tables, coarse, which, ahead, x, hv, hp, head, steps, levels, bhead, bv, bp, lo, inv_step, out,
                   0, hv.shape[1], 0, levels.shape[1] + 1, np.empty((4, x.size)), np.zeros(2, dtype=np.int64))


def _sum_part(tables, coarse, which, ahead, x, hv, hp, head, steps, levels, bhead, bv, bp, lo, inv_step, out, j0,
              j1, p0, p1, work, slots) -> None:
    """_sum_multirate over sources j0 .. j1 - 1 and parts p0 .. p1 - 1 only (part 0 the
    full-rate lags, part l + 1 level l), in the scratch `work` (4, receivers) and `slots`
    (2 integers)."""
    lags = hv.shape[2] // 2
    rows = min(steps, lags)
    n_levels = levels.shape[1]
    one, lag = slots[0:1], slots[1:2]
    for q in range(which.size):
        one[0], a = which[q], ahead[q]
        row = out[q:q + 1]
        m = _aligned_compiled(levels[0, 0] - a, levels[1, 0], steps) if n_levels else rows
        if p0 == 0:
            lag[0] = a
            _sources_compiled(tables, one, lag, x, hv, hp, head, min(m, rows), lo, inv_step, row, 0, 1, j0, j1, work)
        for level in range(n_levels):
            if m >= steps:
                break
            start, size, blocks = levels[0, level], levels[1, level], levels[2, level]
            col, ring, capacity = levels[3, level], levels[4, level], levels[5, level]
            last = level + 1 == n_levels
            following = steps if last else _aligned_compiled(levels[0, level + 1] - a, levels[1, level + 1], steps)
            d = m + a - start
            k0 = d // size
            b0 = steps // size - (steps - m) // size
            n = min((following - m) // size if not last else blocks, (steps - m) // size, blocks - k0, capacity - b0)
            if n > 0 and p0 <= level + 1 < p1:
                lag[0] = col + 2 * d  # block k0, alignment d % size
                _sources_compiled(coarse, one, lag, x, bv, bp, ring + bhead[level] + b0, n, lo, inv_step, row, 1,
                                  2 * size, j0, j1, work)
            m = following


# Reassociation lets the compiler keep the sums in registers.  The compiled loop is cached
# on disk for the installed package only: a copy extracted to a fresh folder would only
# litter the cache.
if numba is not None:
    _block_term = numba.njit(_block_term, inline="always", boundscheck=False, fastmath={"reassoc", "contract"},
                             cache=__name__ == "fmu_track.convolution")
_sources_compiled = None if numba is None else numba.njit(
    _sum_sources, boundscheck=False, nogil=True, fastmath={"reassoc", "contract"},
    cache=__name__ == "fmu_track.convolution")
_sum_compiled = None if numba is None else numba.njit(
    _sum_loop, boundscheck=False, nogil=True, cache=__name__ == "fmu_track.convolution")


def _record(positions, forces, n_phase, hv, hp, state, spacing, inv_step, levels, bhead, sums, bv, bp):
    """A step's forces at their positions into the history (state: its head column and the
    steps recorded) and into the levels' open blocks; the new head and step count."""
    lags = hv.shape[2] // 2
    head = (state[0] - 1) % lags
    state[0], state[1] = head, state[1] + 1
    for j in range(positions.size):
        for c in (head, head + lags):
            _entry_compiled(positions[j], forces[j], spacing, n_phase, inv_step, hv, hp, j, c)
    _push_compiled(positions, forces, state[1], levels, bhead, sums, bv, bp, spacing, n_phase, inv_step)
    return head, state[1]


def _advance_loop(tables, table, forces, positions, hv, hp, state, lo, inv_step, spacing, past, free_state, free,
                  same, displacement, free_out, bounds, coarse, levels, sum_levels, bhead, sums, bv, bp, control,
                  pre_at, pre, partial, work, slots) -> bool:
    """Convolution.advance as one compiled call: the push, the reuse test and the two sums
    (multirate over `sum_levels`, which may be none); `free` is the kept free
    displacement, `free_out` the caller's copy.  False, with nothing done, for a force
    that is not finite, a position outside bounds[0] .. bounds[1], or one that moved more
    than bounds[2] since the last step.  The receivers are the first past.shape[1] sources.
    With a worker (`control` not empty) the free displacement is the worker's sum `pre`,
    taken at `pre_at` before the step, plus the step's own forces, when the wheels' next
    positions are those it guessed; it hands the worker the next guess as soon as the
    step's forces are recorded.  The step takes the chunks of that sum the worker has not
    begun (in `partial`, with the scratch `work` and `slots`)."""
    n = positions.size
    nr = past.shape[1]
    threaded = control.size > 0
    if threaded:
        control[TAKEN] += _chunks_compiled(control, tables, coarse, table, hv, hp, state, sum_levels, bhead, bv, bp,
                                           lo, inv_step, pre_at, partial, work, slots)
        _wait_compiled(control)
        if control[VALID]:
            # In the chunks' order, whoever took them: the same sum to the last bit.
            for r in range(nr):
                pre[r] = 0.0
            for c in range(partial.shape[0]):
                for r in range(nr):
                    pre[r] += partial[c, r]
    for j in range(n):
        if not (math.isfinite(forces[j]) and bounds[0] <= positions[j] <= bounds[1]
                and (j >= nr or abs(positions[j] - past[1, j]) <= bounds[2])):
            return False
    head, steps = _record_compiled(positions, forces, tables.shape[1], hv, hp, state, spacing, inv_step, levels,
                                   bhead, sums, bv, bp)
    at = positions[:nr]
    ahead_at = np.empty(nr)
    for j in range(nr):  # loops, not array expressions: each of those allocates
        ahead_at[j] = 3 * at[j] - 3 * past[1, j] + past[0, j]
    guessed = threaded and control[VALID] != 0
    for j in range(nr):
        guessed = guessed and abs(ahead_at[j] - pre_at[j]) <= same
    if guessed:
        ahead_at[:] = pre_at
    if threaded and control[STOP] == 0:  # an advancer outliving close() sums in the call
        # The worker starts on the next step's sum now, the history being complete: where
        # the wheels will be a step after next, if they keep their acceleration.
        for j in range(nr):
            pre_at[j] = 6 * at[j] - 8 * past[1, j] + 3 * past[0, j]
        control[VALID] = 1
        control[DONE] = 0
        _store_release(control, NEXT, 0)
    which = np.full(1, table, dtype=np.int64)
    now, later = np.zeros(1, dtype=np.int64), np.ones(1, dtype=np.int64)
    reuse = free_state[0] != 0.0
    for j in range(nr):
        reuse = reuse and abs(positions[j] - free_state[1 + j]) <= same
    out = np.zeros((1, nr))
    if reuse:
        _sum_compiled(tables, which, now, free_state[1:], hv, hp, head, 1, lo, inv_step, out, 0, 1)
        for j in range(nr):
            displacement[j] = free[j] + out[0, j]
    else:
        _multirate_compiled(tables, coarse, which, now, at, hv, hp, head, steps, sum_levels, bhead, bv, bp,
                            lo, inv_step, out)
        displacement[:] = out[0]
    out[0] = 0.0
    if guessed:
        # The blocks are aligned on the absolute step count, so the worker's sum and the
        # step's own forces are the terms of the full sum, to rounding.
        _sum_compiled(tables, which, later, ahead_at, hv, hp, head, 1, lo, inv_step, out, 0, 1)
        out[0] += pre
        control[AHEAD] += 1
    else:
        _multirate_compiled(tables, coarse, which, later, ahead_at, hv, hp, head, steps, sum_levels, bhead, bv,
                            bp, lo, inv_step, out)
    free[:] = out[0]
    free_out[:] = out[0]
    past[0] = past[1]
    past[1] = at
    free_state[0] = 1.0
    free_state[1:] = ahead_at
    return True


def _defects_loop(forces, positions, bounds, past, at, tables, in_tail, rows, fixed, all_forces, all_positions, u,
                  ahead, main, periodic, displacement, free) -> bool:
    """WithDefects.advance as one compiled call: the wheels' forces into the defects' own
    convolution (`fixed`), each defect's force over this step and the next (rows[0], rows[1]),
    the main convolution's step (`main`, Convolution.advancer's arguments, on all_forces and
    all_positions) and the next step's fixed forces' one-step response at the wheels' free
    positions.  False, with nothing done, for the inputs the main step refuses."""
    nw, nd = forces.size, at.size
    for j in range(nw):
        if not (math.isfinite(forces[j]) and bounds[0] <= positions[j] <= bounds[1]
                and abs(positions[j] - past[1, j]) <= bounds[2]):
            return False
    for k in range(nd):
        if not bounds[0] <= at[k] <= bounds[1]:
            return False  # as the main step would, before anything is pushed
    ftables, fcoarse, fhv, fhp, fstate, flo, finv, fspacing, flevels, fbhead, fsums, fbv, fbp = fixed
    head, steps = _record_compiled(positions, forces, ftables.shape[1], fhv, fhp, fstate, fspacing, finv, flevels,
                                   fbhead, fsums, fbv, fbp)
    flags = fhv.shape[2] // 2
    x1, out = np.zeros(1), np.zeros((1, 1))
    which, lag = np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64)
    for k in range(nd):
        x1[0], which[0] = at[k], tables[k]
        for a in range(2):
            lag[0], out[0, 0] = a, 0.0
            if in_tail[k]:
                _multirate_compiled(ftables, fcoarse, which, lag, x1, fhv, fhp, head, steps, flevels, fbhead, fbv,
                                    fbp, flo, finv, out)
            else:
                _sum_compiled(ftables, which, lag, x1, fhv, fhp, head, min(steps, flags), flo, finv, out, 0, 1)
            rows[a, k] = out[0, 0]
    for j in range(nw):
        all_forces[j], all_positions[j] = forces[j], positions[j]
    for k in range(nd):
        all_forces[nw + k], all_positions[nw + k] = rows[0, k], at[k]
    if not _advance_compiled(*main):
        return False  # not reached: the sources passed the same tests, and the fixed forces are finite
    mtables, table, lo, inv_step, spacing, free_state = periodic
    hv, hp = np.zeros((3, nd, 1)), np.zeros((2, nd, 1), dtype=np.int64)
    for k in range(nd):
        _entry_compiled(at[k], rows[1, k], spacing, mtables.shape[1], inv_step, hv, hp, k, 0)
    coming = np.zeros((1, nw))
    which[0], lag[0] = table, 0
    _sum_compiled(mtables, which, lag, free_state[1:], hv, hp, 0, 1, lo, inv_step, coming, 0, 1)
    for j in range(nw):
        displacement[j] = u[j]
        free[j] = ahead[j] + coming[0, j]
    return True


def _sum_chunks(control, tables, coarse, table, hv, hp, state, levels, bhead, bv, bp, lo, inv_step, at,
                partial, work, slots) -> int:
    """Take chunks of the worker's sum (the free displacement at `at` two steps after the
    newest, from the forces recorded so far) until none is left: chunk c < n (the
    sources) is source c's full-rate lags, chunk n + j source j's levels, each into its row
    of `partial`.  Both threads take them, the worker first; work and slots: the taker's
    scratch, (4, receivers) and 4 integers.  Returns how many it took."""
    n, chunks = hv.shape[1], control[CHUNKS]
    slots[0], slots[1] = table, 2
    taken = 0
    while True:
        c = _fetch_add(control, NEXT, 1)
        if c >= chunks:
            return taken
        taken += 1
        j = c % n
        row = partial[c:c + 1]
        for r in range(row.shape[1]):
            row[0, r] = 0.0
        p0, p1 = (0, 1) if c < n else (1, levels.shape[1] + 1)
        _part_compiled(tables, coarse, slots[0:1], slots[1:2], at, hv, hp, state[0], state[1], levels, bhead, bv, bp,
                       lo, inv_step, row, j, j + 1, p0, p1, work, slots[2:4])
        _fetch_add(control, DONE, 1)


def _sum_ahead(control, tables, coarse, table, hv, hp, state, levels, bhead, bv, bp, lo, inv_step, at,
               partial) -> None:
    """The worker thread's loop, until told to stop: it takes the chunks of each sum as
    they are handed out (_sum_chunks).  It spins while it waits, then yields, then
    sleeps."""
    work, slots = np.zeros((4, at.size)), np.zeros(4, dtype=np.int64)
    chunks = control[CHUNKS]
    waited = 0
    while True:
        if _load_acquire(control, NEXT) < chunks:
            _chunks_compiled(control, tables, coarse, table, hv, hp, state, levels, bhead, bv, bp, lo, inv_step, at,
                             partial, work, slots)
            waited = 0
        elif _load_acquire(control, STOP) != 0:
            return
        else:
            waited += 1
            _pause_compiled(waited)


def _pause(waited) -> None:
    if waited > SPINS + YIELDS:
        _usleep(100)
    elif waited > SPINS:
        _sched_yield()


def _wait(control) -> None:
    """Until every chunk handed out is finished."""
    waited = 0
    while _load_acquire(control, DONE) < control[CHUNKS]:
        waited += 1
        if waited > SPINS:
            _sched_yield()


def _stop(control) -> None:
    _wait_compiled(control)
    _store_release(control, STOP, 1)


def _end_worker(control, thread) -> None:
    _stop_compiled(control)
    thread.join()


def worker_default() -> bool:
    """Whether a track step should sum ahead on a worker thread (Convolution.advancer):
    with the compiled sums, on a POSIX system, unless the environment sets
    TRACKFMU_WORKER=0, while this process has a processor free for one: the workers
    already running (of every track FMU in the process, whatever its copy of this module)
    leave one processor to the master."""
    if not WORKER_AVAILABLE or os.environ.get("TRACKFMU_WORKER", "1").strip() == "0":
        return False
    cpus = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else range(os.cpu_count() or 1)
    running = sum(t.name == WORKER_NAME and t.is_alive() for t in threading.enumerate())
    return running < len(cpus) - 1


if numba is None:
    _aligned_compiled = _entry_compiled = _push_compiled = _multirate_compiled = _part_compiled = None
    _record_compiled = None
else:
    _aligned_compiled, _entry_compiled, _push_compiled, _multirate_compiled, _part_compiled, _record_compiled = (
        numba.njit(f, boundscheck=False, nogil=True, cache=__name__ == "fmu_track.convolution")
        for f in (_aligned, _entry, _push_blocks, _sum_multirate, _sum_part, _record))

_advance_compiled = None if numba is None else numba.njit(
    _advance_loop, boundscheck=False, nogil=True, cache=__name__ == "fmu_track.convolution")
_defects_compiled = None if numba is None else numba.njit(
    _defects_loop, boundscheck=False, nogil=True, cache=__name__ == "fmu_track.convolution")


# --- the worker's handshake ----------------------------------------------------------
# The two threads share `control` through atomic loads, stores and additions: the stores
# before a release (the history, the guess, a chunk of the sum) are seen by the thread
# whose acquire reads it, and the compiler may not hoist a load out of a waiting loop.
WORKER_AVAILABLE = numba is not None and os.name == "posix"
if numba is not None:
    @intrinsic
    def _load_acquire(typingctx, array, index):
        def codegen(context, builder, signature, args):
            data = context.make_array(signature.args[0])(context, builder, args[0]).data
            return builder.load_atomic(builder.gep(data, [args[1]]), "acquire", 8)
        return array.dtype(array, types.intp), codegen

    @intrinsic
    def _fetch_add(typingctx, array, index, value):
        """array[index] += value, atomically; the value before."""
        def codegen(context, builder, signature, args):
            data = context.make_array(signature.args[0])(context, builder, args[0]).data
            return builder.atomic_rmw("add", builder.gep(data, [args[1]]), args[2], "acq_rel")
        return array.dtype(array, types.intp, array.dtype), codegen

    @intrinsic
    def _store_release(typingctx, array, index, value):
        def codegen(context, builder, signature, args):
            data = context.make_array(signature.args[0])(context, builder, args[0]).data
            builder.store_atomic(args[2], builder.gep(data, [args[1]]), "release", 8)
            return context.get_dummy_value()
        return types.void(array, types.intp, array.dtype), codegen

    if WORKER_AVAILABLE:
        _sched_yield = types.ExternalFunction("sched_yield", types.int32())
        _usleep = types.ExternalFunction("usleep", types.int32(types.uint32))
    else:  # never called: the worker is POSIX only
        _sched_yield = numba.njit(lambda: 0)
        _usleep = numba.njit(lambda microseconds: 0)
    _pause_compiled, _wait_compiled, _stop_compiled, _chunks_compiled, _ahead_compiled = (
        numba.njit(f, boundscheck=False, nogil=True, cache=__name__ == "fmu_track.convolution")
        for f in (_pause, _wait, _stop, _sum_chunks, _sum_ahead))
else:
    _pause_compiled = _wait_compiled = _stop_compiled = _chunks_compiled = _ahead_compiled = None
