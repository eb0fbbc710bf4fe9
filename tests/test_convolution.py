"""The convolution sum: the numpy sum against the definition written out term by term, the
compiled loop against the numpy sum, the compiled Gauss-Seidel step against the same step
made of pushes and sums, and the multirate tail against the plain sum."""
import math
import time

import numpy as np
import pytest

from fmu_track.convolution import MULTIRATE_TOP_SPEED, Convolution, multirate_plan
from fmu_track.kernel import build_kernel
from fmu_track.site import load_site


@pytest.fixture(scope="module")
def kernel():
    return build_kernel(load_site("kingston-site1").track(), 5e-4, phases=4, reach=3.0)


def bilinear(kernel, name, offset, source, lag):
    """h(offset, source position in the bay, lag) by bilinear interpolation of the table,
    zero outside the offsets and beyond the kernel's lags."""
    table = kernel.tables[name]
    o = (offset - kernel.offsets[0]) / (kernel.offsets[1] - kernel.offsets[0])
    if o < 0 or o >= kernel.offsets.size - 1 or not 1 <= lag <= table.shape[2]:
        return 0.0
    step = kernel.spacing / kernel.phases.size
    s = (source % kernel.spacing) / step
    i, p = int(np.floor(o)), int(np.floor(s))
    w, wp = o - i, s - p
    q = (p + 1) % kernel.phases.size
    return ((1 - wp) * ((1 - w) * table[p, i, lag - 1] + w * table[p, i + 1, lag - 1])
            + wp * ((1 - w) * table[q, i, lag - 1] + w * table[q, i + 1, lag - 1]))


def history(kernel, steps, rng):
    """Two wheels moving with a varying speed and jitter, one wheel far beyond the reach."""
    t = np.arange(steps) * kernel.dt
    x = np.stack([1.0 + 40 * t + 20 * t ** 2, 1.0 + 40 * t + 20 * t ** 2 - 2.5, 1.0 + 40 * t + 30.0], axis=1)
    x += 0.004 * rng.standard_normal(x.shape)
    f = 1e5 + 2e4 * rng.standard_normal(x.shape)
    return x, f


def test_the_numpy_sum_is_the_definition(kernel):
    rng = np.random.default_rng(7)
    steps = kernel.lags + 17  # the history buffer has wrapped
    x, f = history(kernel, steps, rng)
    conv = Convolution(kernel, 3, compiled=False)
    for n in range(steps):
        conv.push(f[n], x[n])
    receivers = np.array([x[-1, 0], x[-1, 1] + 0.3, x[-1, 0] + 2.9, x[-1, 2] - 1.0])
    for name, ahead in (("displacement", 0), ("velocity", 0), ("displacement", 1), ("displacement", 3)):
        got = conv.response(name, receivers, ahead)
        want = [sum(bilinear(kernel, name, r - x[k, j], x[k, j], steps + ahead - k) * f[k, j]
                    for k in range(steps) for j in range(3)) for r in receivers]
        assert np.allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())


def test_the_compiled_loop_equals_the_numpy_sum(kernel):
    pytest.importorskip("numba")
    rng = np.random.default_rng(8)
    x, f = history(kernel, 2 * kernel.lags + 5, rng)
    plain, compiled = Convolution(kernel, 3, compiled=False), Convolution(kernel, 3, compiled=True, multirate=False)
    receivers = np.concatenate([x[-1], x[-1, :1] + [2.9, -2.9, 3.5, -40.0]])
    wanted = [("displacement", 0), ("velocity", 0), ("displacement", 1), ("displacement", kernel.lags + 1)]
    for n in range(x.shape[0]):
        plain.push(f[n], x[n])
        compiled.push(f[n], x[n])
        if n in (0, 3, kernel.lags - 1, x.shape[0] - 1):
            for a, b in zip(plain.responses(receivers, wanted), compiled.responses(receivers, wanted)):
                assert np.allclose(a, b, rtol=1e-12, atol=1e-12 * max(np.abs(a).max(), 1e-30))
    assert np.allclose(plain.one_step_compliance(x[-1, :2], x[-1, :2]),
                       compiled.one_step_compliance(x[-1, :2], x[-1, :2]), rtol=1e-12)


def test_a_negative_lead_is_refused(kernel):
    conv = Convolution(kernel, 1)
    conv.push([1.0], [0.0])
    with pytest.raises(ValueError, match="steps ahead"):
        conv.response("displacement", [0.0], ahead=-1)


def wheels_run(kernel, conv, steps, rng):
    """Four wheels accelerating through the bay under forces with 60 and 180 Hz parts and
    white noise, stepped with advance(); returns the displacements and free displacements
    (steps, 4) and the last positions."""
    t = (np.arange(steps) + 1) * kernel.dt
    x = 0.5 + np.array([0.0, -2.5, -14.0, -16.5])[None, :] + (40 * t + 15 * t ** 2)[:, None]
    force = 1e5 * (1 + 0.2 * np.sin(2 * np.pi * 60 * t)[:, None] + 0.1 * np.sin(2 * np.pi * 180 * t + 1)[:, None]
                   + 0.05 * rng.standard_normal(x.shape))
    u, free = np.zeros((steps, 4)), np.zeros((steps, 4))
    before = np.stack([x[0] - 2 * 40 * kernel.dt, x[0] - 40 * kernel.dt])
    conv.start(before, x[0], np.zeros(4), np.zeros(4))
    for n in range(steps):
        conv.advance(force[n], x[n], u[n], free[n])
    return u, free, x[-1]


def test_the_compiled_step_is_the_step_made_of_pushes_and_sums(kernel):
    pytest.importorskip("numba")
    runs = [wheels_run(kernel, Convolution(kernel, 4, compiled=c, multirate=False), 2 * kernel.lags + 9,
                       np.random.default_rng(3)) for c in (False, True)]
    for a, b in zip(runs[0][:2], runs[1][:2]):
        assert np.allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(a).max())


def test_the_bound_step_is_advance_and_refuses_bad_inputs_untouched(kernel):
    """What the track FMU calls every step: advancer() on arrays in place gives advance()'s
    outputs; a force that is not finite or a wheel outside the bounds leaves everything as
    it was."""
    pytest.importorskip("numba")
    plain, bound = Convolution(kernel, 4), Convolution(kernel, 4)
    rng = np.random.default_rng(5)
    steps = kernel.lags + 11
    u, free, _ = wheels_run(kernel, plain, steps, rng)
    forces, positions, u_in_place, free_in_place = (np.zeros(4) for _ in range(4))
    step = bound.advancer(forces, positions, u_in_place, free_in_place, -20.0, 60.0)
    rng = np.random.default_rng(5)
    t = (np.arange(steps) + 1) * kernel.dt
    x = 0.5 + np.array([0.0, -2.5, -14.0, -16.5])[None, :] + (40 * t + 15 * t ** 2)[:, None]
    f = 1e5 * (1 + 0.2 * np.sin(2 * np.pi * 60 * t)[:, None] + 0.1 * np.sin(2 * np.pi * 180 * t + 1)[:, None]
               + 0.05 * rng.standard_normal(x.shape))
    bound.start(np.stack([x[0] - 2 * 40 * kernel.dt, x[0] - 40 * kernel.dt]), x[0], np.zeros(4), np.zeros(4))
    for n in range(steps):
        forces[:], positions[:] = f[n], x[n]
        assert step()
        assert np.array_equal(u_in_place, u[n]) and np.array_equal(free_in_place, free[n])
    state = [a.copy() for a in (bound._hv, bound._hp, bound._state, bound._past, bound._free_state)]
    for bad_force, bad_position in ((np.nan, 30.0), (np.inf, 30.0), (1e5, 60.5), (1e5, -20.1), (1e5, np.nan)):
        forces[:], positions[:] = 1e5, 30.0
        forces[2], positions[1] = bad_force, bad_position
        assert not step()
        for before, now in zip(state, (bound._hv, bound._hp, bound._state, bound._past, bound._free_state)):
            assert np.array_equal(before, now)
    with pytest.raises(ValueError, match="must be finite"):
        bound.advance([1e5, np.nan, 1e5, 1e5], x[-1], np.zeros(4), np.zeros(4))


def bound_run(kernel, conv, steps, threaded, jitter=0.0, push_at=None, close_at=None, pause=0.0):
    """The wheels of wheels_run (accelerating, so the worker's guess holds) stepped by an
    advancer on arrays in place, with or without the worker thread; `jitter` (m) moves the
    wheels off any guess, `push_at` pushes one force from outside the step there, `close_at`
    ends the worker there and goes on with the same advancer, `pause` (s) waits after each
    step.  Returns the displacements and free displacements."""
    rng = np.random.default_rng(11)
    t = (np.arange(-2, steps) + 1) * kernel.dt  # and the two steps before the first, on the same path
    x = 0.5 + np.array([0.0, -2.5, -14.0, -16.5])[None, :] + (40 * t + 15 * t ** 2)[:, None]
    x += jitter * rng.standard_normal(x.shape)
    before, x, t = x[:2], x[2:], t[2:]
    f = 1e5 * (1 + 0.2 * np.sin(2 * np.pi * 60 * t)[:, None] + 0.05 * rng.standard_normal(x.shape))
    forces, positions, u_now, free_now = (np.zeros(4) for _ in range(4))
    step = conv.advancer(forces, positions, u_now, free_now, -20.0, 80.0, ahead_thread=threaded)
    conv.start(before, x[0], np.zeros(4), np.zeros(4))
    u, free = np.zeros((steps, 4)), np.zeros((steps, 4))
    for n in range(steps):
        if n == push_at:
            conv.push(f[n], x[n] + 0.1)
        if n == close_at:
            conv.close()
        forces[:], positions[:] = f[n], x[n]
        assert step()
        u[n], free[n] = u_now, free_now
        if pause:
            time.sleep(pause)
    return u, free


@pytest.mark.parametrize("jitter", [0.0, 1e-3])
def test_the_worker_thread_gives_the_step_summed_in_the_call(kernel, jitter):
    """advancer(ahead_thread=True): the free displacement's sum over the forces before the
    step is taken on a worker thread, where the wheels will be if they keep their
    acceleration, while the caller gets on with its part of the step.  Wheels that keep it
    take that sum every step but the first three, and the outputs are the step's summed in the
    call to rounding (the blocks are aligned on the absolute step count, so the two sums
    split the same terms); wheels that do not (jitter) never take it, and the outputs are
    the same."""
    pytest.importorskip("numba")
    from fmu_track import convolution
    if not convolution.WORKER_AVAILABLE:
        pytest.skip("the worker thread is POSIX only")
    steps = 2 * kernel.lags + 9
    alone, threaded = Convolution(kernel, 4), Convolution(kernel, 4)
    assert alone.levels
    want = bound_run(kernel, alone, steps, False, jitter)
    got = bound_run(kernel, threaded, steps, True, jitter)
    # The first step repeats the start's positions, so the first three guesses miss.
    assert threaded.steps_ahead == (0 if jitter else steps - 3)
    for a, b in zip(want, got):
        assert np.abs(a - b).max() <= 1e-12 * np.abs(a).max()
    threaded.close()


def test_the_sum_ahead_is_the_same_to_the_last_bit_whichever_thread_takes_its_chunks(kernel):
    """The worker's sum comes in chunks, and a step that finds some not yet begun takes
    them itself: a caller stepping back to back takes many, one that waits after each
    step leaves them all to the worker.  The chunks are added in their own order, so the
    outputs are the same to the last bit, and within rounding of the step without a
    worker."""
    pytest.importorskip("numba")
    from fmu_track import convolution
    if not convolution.WORKER_AVAILABLE:
        pytest.skip("the worker thread is POSIX only")
    steps = kernel.lags + 40
    runs, taken = [], []
    for pause in (0.0, 2e-4, 0.0):
        conv = Convolution(kernel, 4)
        runs.append(bound_run(kernel, conv, steps, True, pause=pause))
        assert conv.steps_ahead == steps - 3
        taken.append(conv.chunks_taken)
        conv.close()
    assert taken[0] > 0 or taken[2] > 0, taken
    for a, b in zip(runs[0], runs[1]):
        assert np.array_equal(a, b)
    for a, b in zip(runs[0], runs[2]):
        assert np.array_equal(a, b)
    want = bound_run(kernel, Convolution(kernel, 4), steps, False)
    for a, b in zip(want, runs[0]):
        assert np.abs(a - b).max() <= 1e-12 * np.abs(a).max()


def test_the_worker_thread_ends_and_waits_for_the_history_to_change(kernel):
    """A push from outside the step waits for the worker and drops its sum, so the next step
    sums in the call and gives what the step without a worker gives; close() ends the
    thread, and so does collecting the convolution; an advancer used after close() sums in
    its calls."""
    pytest.importorskip("numba")
    import gc
    from fmu_track import convolution
    if not convolution.WORKER_AVAILABLE:
        pytest.skip("the worker thread is POSIX only")
    steps = kernel.lags + 20
    alone, threaded = Convolution(kernel, 4), Convolution(kernel, 4)
    want = bound_run(kernel, alone, steps, False, push_at=kernel.lags)
    got = bound_run(kernel, threaded, steps, True, push_at=kernel.lags)
    assert threaded.steps_ahead == steps - 4
    for a, b in zip(want, got):
        assert np.abs(a - b).max() <= 1e-12 * np.abs(a).max()
    thread = threaded._worker.peek()[2][1]
    assert thread.is_alive()
    threaded.close()
    assert not thread.is_alive()
    bound_run(kernel, threaded, 10, True)  # a new advancer starts another
    thread = threaded._worker.peek()[2][1]
    assert thread.is_alive()
    del threaded
    gc.collect()
    thread.join(timeout=10)
    assert not thread.is_alive()
    # An advancer that outlives close() sums in its calls, as one without a worker.
    threaded = Convolution(kernel, 4)
    got = bound_run(kernel, threaded, steps, True, close_at=kernel.lags)
    want = bound_run(kernel, Convolution(kernel, 4), steps, False)
    assert threaded.steps_ahead == kernel.lags - 3 and not threaded.threaded
    for a, b in zip(want, got):
        assert np.abs(a - b).max() <= 1e-12 * np.abs(a).max()


def test_the_multirate_tail_keeps_the_plain_sum(kernel):
    """Against the plain sum: the levels are in use, the displacements of a run with varying
    speed and force stay within 1e-3 of the peak (measured 4.1e-4 here, 1.3e-4 on the 1e-4 s
    Kingston kernel), and what the levels do not serve (the velocity table, which they do not
    fit, and a response further ahead than the full-rate lags) is the plain sum exactly."""
    pytest.importorskip("numba")
    tail, plain = Convolution(kernel, 4, multirate=True), Convolution(kernel, 4, multirate=False)
    assert tail.levels, "the kernel should have a tail worth summing over blocks"
    assert tail._index["velocity"] not in tail._tail_tables, "the test should hold a table summed at full rate"
    steps = 3 * kernel.lags
    (u_tail, free_tail, x), (u_plain, free_plain, _) = (wheels_run(kernel, c, steps, np.random.default_rng(4))
                                                       for c in (tail, plain))
    peak = np.abs(u_plain).max()
    assert np.abs(u_tail - u_plain).max() <= 1e-3 * peak
    assert np.abs(free_tail - free_plain).max() <= 1e-3 * peak
    wanted = [("velocity", 0), ("displacement", 2), ("displacement", kernel.lags + 1)]
    for name, a, b in zip(wanted, tail.responses(x + 0.3, wanted), plain.responses(x + 0.3, wanted)):
        exact = tail._index[name[0]] not in tail._tail_tables or name[1] > tail.levels[0][0]
        scale = max(np.abs(b).max(), 1e-30)
        assert np.abs(a - b).max() <= (1e-12 if exact else 1e-3) * scale, name


def test_the_multirate_tail_is_exact_for_a_force_changing_linearly(kernel):
    """A block's kernel line (mean and slope) is exact for a wheel at rest under a force
    that changes linearly over the block: a load standing still for the whole memory and
    growing steadily gives what the plain sum gives, to rounding.  A constant force, the
    static deflection, is the special case."""
    pytest.importorskip("numba")
    conv = Convolution(kernel, 1, multirate=True)
    assert conv.levels
    plain = Convolution(kernel, 1, multirate=False)
    receivers = [0.2, 1.0, -0.7]
    for growth in (0.0, 40.0):  # N a step
        for c in (conv, plain):
            c.clear()
            for n in range(kernel.lags + 5):
                c.push([1e5 + growth * n], [0.2])
        assert np.allclose(conv.response("displacement", receivers), plain.response("displacement", receivers),
                           rtol=1e-10, atol=0), growth


def test_the_multirate_response_is_continuous_in_the_receiver_position(kernel):
    """A receiver a nanometre either side of a table cell's edge sees the same response:
    the track FMU reuses a free response computed where the wheels were forecast to be,
    which is only right if nothing in the sum jumps between cells.  The edges probed are
    those the blocks meet: a cell boundary of the offset from each block's mean position."""
    pytest.importorskip("numba")
    conv = Convolution(kernel, 4, multirate=True)
    assert conv.levels
    wheels_run(kernel, conv, 3 * kernel.lags, np.random.default_rng(6))
    tail, cell = conv._tail, kernel.offsets[1] - kernel.offsets[0]
    ring, capacity = tail.levels[4, 0], tail.levels[5, 0]
    means = tail.v[0, 0, ring + tail.head[0] + np.arange(capacity)] / conv._inv_step  # source 1's blocks
    near = np.round(-kernel.offsets[0] / cell) + np.arange(-2, 3)  # offsets of -2 to 2 cells
    edges = (means[:, None] + kernel.offsets[0] + near[None, :] * cell).ravel()
    for ahead in (0, 1):
        below, above = (conv.response("displacement", edges + shift, ahead) for shift in (-1e-9, 1e-9))
        assert np.abs(above - below).max() <= 1e-7 * np.abs(below).max()


def test_the_block_tables_hold_each_blocks_mean_and_slope_block_by_block(kernel):
    """Each level's table holds, for every block m and alignment r, the kernel's mean over
    the block's lags and its least-squares slope, side by side, the alignments of one block
    next to each other (column col + 2 (m size + r)): against the block's lags averaged
    here, for every level of the test kernel."""
    pytest.importorskip("numba")
    conv = Convolution(kernel, 1)
    t = conv._tail
    assert len(conv.levels) >= 2
    table = kernel.tables["displacement"]
    lags = table.shape[-1]
    padded = np.concatenate([table, np.zeros(table.shape[:-1] + (64,))], axis=-1)
    coarse = t.tables[conv._index["displacement"], :, :table.shape[1]]
    atol = 1e-12 * np.abs(table).max()
    for level, (start, size) in enumerate(conv.levels):
        u = np.arange(size) - (size - 1) / 2
        for m in range(t.blocks[level]):
            for r in range(size):
                first = start + r + m * size
                if first >= lags:
                    continue
                block = padded[..., first:first + size]
                c = t.col[level] + 2 * (m * size + r)
                assert np.allclose(coarse[..., c], block.mean(axis=-1), rtol=0, atol=atol)
                assert np.allclose(coarse[..., c + 1], (block * u).sum(axis=-1) / (u * u).sum(), rtol=0, atol=atol)


def test_a_plan_given_is_the_plan_worked_out_and_a_bad_one_is_refused(kernel):
    """The track FMU ships its multirate plan; the convolution given it sums as the one that
    works it out, and a plan that does not fit the kernel is refused with the reason."""
    pytest.importorskip("numba")
    plan = multirate_plan(kernel)
    assert plan["levels"] and plan["tables"] == ["displacement"]
    worked, given = Convolution(kernel, 4), Convolution(kernel, 4, plan=plan)
    assert given.levels == worked.levels and given._tail_tables == worked._tail_tables
    runs = [wheels_run(kernel, c, 2 * kernel.lags, np.random.default_rng(7))[0] for c in (worked, given)]
    assert np.array_equal(*runs)
    for bad, reason in (({"levels": [[4, 3]], "tables": ["displacement"]}, "does not fit"),
                        ({"levels": [[kernel.lags, 4]], "tables": ["displacement"]}, "does not fit"),
                        ({"levels": plan["levels"], "tables": ["velocity"]}, "hold the displacement"),
                        ({"levels": plan["levels"]}, "must be"),
                        ({**plan, "top_speed": -1.0}, "must be a speed > 0")):
        with pytest.raises(ValueError, match=reason):
            Convolution(kernel, 4, plan=bad)
    # A plan from an FMU built before plans carried their speed is one for MULTIRATE_TOP_SPEED.
    old = Convolution(kernel, 4, plan={"levels": plan["levels"], "tables": plan["tables"]})
    assert old.top_speed == MULTIRATE_TOP_SPEED == plan["top_speed"]


def test_a_plan_for_slower_wheels_blocks_no_later_and_keeps_the_plain_sum_at_its_speed(kernel):
    """The travel within a block is part of the tail's error bound: a plan for wheels up to
    45 m/s starts each block size no later than the one for 100 m/s, and a run at about
    40 m/s on it stays within 1e-3 of the peak of the plain sum.  The plan carries its speed,
    which the track FMU warns above."""
    pytest.importorskip("numba")
    slow, fast = multirate_plan(kernel, top_speed=45.0), multirate_plan(kernel)
    assert slow["top_speed"] == 45.0 and fast["top_speed"] == MULTIRATE_TOP_SPEED
    starts = {size: start for start, size in fast["levels"]}
    assert slow["levels"] and all(start <= starts.get(size, kernel.lags) for start, size in slow["levels"])
    tail, plain = Convolution(kernel, 4, plan=slow), Convolution(kernel, 4, multirate=False)
    assert tail.top_speed == 45.0 and plain.top_speed == math.inf
    steps = 3 * kernel.lags
    (u_tail, free_tail, _), (u_plain, free_plain, _) = (wheels_run(kernel, c, steps, np.random.default_rng(4))
                                                       for c in (tail, plain))
    peak = np.abs(u_plain).max()
    assert np.abs(u_tail - u_plain).max() <= 1e-3 * peak
    assert np.abs(free_tail - free_plain).max() <= 1e-3 * peak
    with pytest.raises(ValueError, match="must be a speed > 0"):
        multirate_plan(kernel, top_speed=0.0)


def test_warm_up_compiles_what_a_run_then_uses(kernel):
    """The track FMU warms the loops up when it is instantiated, on a small kernel: a run
    must then find every loop it calls already compiled for its argument types."""
    pytest.importorskip("numba")
    from fmu_track import convolution
    names = ("_advance_compiled", "_entry_compiled", "_multirate_compiled", "_push_compiled", "_sum_compiled",
             "_ahead_compiled", "_wait_compiled", "_stop_compiled", "_pause_compiled", "_record_compiled",
             "_sources_compiled", "_part_compiled", "_chunks_compiled")
    convolution.warm_up(4)
    compiled = {name: len(getattr(convolution, name).signatures) for name in names}
    conv = Convolution(kernel, 4)
    wheels_run(kernel, conv, kernel.lags + 20, np.random.default_rng(5))
    conv.responses(np.array([0.5, 1.0]), [("displacement", 0), ("velocity", 2)])
    conv.newest("displacement", np.array([0.5]))
    if convolution.WORKER_AVAILABLE:
        threaded = Convolution(kernel, 4)
        bound_run(kernel, threaded, kernel.lags + 20, True)
        threaded.close()
    assert {name: len(getattr(convolution, name).signatures) for name in names} == compiled
