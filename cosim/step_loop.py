"""The master's step loop as compiled code: the FMUs' fmi2SetReal, fmi2DoStep and fmi2GetReal
called through their function pointers, with the connections passed between the calls, so
that a step costs what the FMUs' own calls cost and nothing of Python's around them.

The master (cosim.master) loads, instantiates and initialises the FMUs with fmpy and hands
this loop flat arrays: the FMUs' inputs and outputs side by side, the connections as
(source output, target input, scale) entries grouped by target, and the rail inputs of
third-party vehicles (the track's free displacement plus its compliance times the
vehicle's force forecast from its last two).  The loop holds the interpreter lock, so an
FMU's callbacks into Python (pythonfmu's FMUs, fmpy's logger) run as they would from Python.
"""
from dataclasses import dataclass

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

_CHAR_P = ir.IntType(8).as_pointer()
_STATUS = ir.IntType(32)


@intrinsic
def _get_or_set(typingctx, function, component, vrs, n, values):
    """fmi2Status fmi2SetReal/fmi2GetReal(fmi2Component, const fmi2ValueReference*, size_t,
    fmi2Real*), each argument an address (int)."""
    def codegen(context, builder, signature, args):
        # size_t is as wide as an address, as intp is.
        fn = ir.FunctionType(_STATUS, [_CHAR_P, ir.IntType(32).as_pointer(), args[3].type,
                                       ir.DoubleType().as_pointer()])
        f = builder.inttoptr(args[0], fn.as_pointer())
        return builder.call(f, [builder.inttoptr(args[1], _CHAR_P), builder.inttoptr(args[2], fn.args[1]), args[3],
                                builder.inttoptr(args[4], fn.args[3])])
    return types.int32(types.intp, types.intp, types.intp, types.intp, types.intp), codegen


@intrinsic
def _do_step(typingctx, function, component, t, h):
    """fmi2Status fmi2DoStep(fmi2Component, fmi2Real t, fmi2Real h, fmi2Boolean newStep = true)."""
    def codegen(context, builder, signature, args):
        fn = ir.FunctionType(_STATUS, [_CHAR_P, ir.DoubleType(), ir.DoubleType(), ir.IntType(32)])
        f = builder.inttoptr(args[0], fn.as_pointer())
        return builder.call(f, [builder.inttoptr(args[1], _CHAR_P), args[2], args[3], ir.Constant(ir.IntType(32), 1)])
    return types.int32(types.intp, types.intp, types.float64, types.float64), codegen


@dataclass
class Plan:
    """What the loop needs, per unit in stepping order (index u):

    calls[u] = (component, fmi2SetReal, fmi2GetReal, fmi2DoStep) addresses; inputs of unit u
    are inputs[in_at[u]:in_at[u + 1]], the first step_inputs[u] of them passed each step,
    with their value references in in_vrs (same layout); outputs read after each step in
    values[out_at[u]:out_at[u + 1]], value references in out_vrs.  feeds: rows (source
    index in values, target index in inputs, scale), those of unit u at
    feed_at[u]:feed_at[u + 1]; forecasts the same with rows (free, compliance, force
    indices in values, force scale, target index in inputs, scale) and `last`, each
    force as last passed."""

    calls: np.ndarray        # (units, 4) int64 addresses
    inputs: np.ndarray       # float64
    in_vrs: np.ndarray       # uint32
    in_at: np.ndarray        # (units + 1,) int64
    step_inputs: np.ndarray  # (units,) int64
    values: np.ndarray       # float64
    out_vrs: np.ndarray      # uint32
    out_at: np.ndarray       # (units + 1,) int64
    feeds: np.ndarray        # (n, 3) float64: source, target, scale
    feed_at: np.ndarray      # (units + 1,) int64
    forecasts: np.ndarray    # (n, 6) float64
    forecast_at: np.ndarray  # (units + 1,) int64
    last: np.ndarray         # (n,) float64


def _write(u, inputs, in_vrs, in_at, step_inputs, values, feeds, feed_at, forecasts, forecast_at, last, calls):
    for k in range(feed_at[u], feed_at[u + 1]):
        inputs[int(feeds[k, 1])] = values[int(feeds[k, 0])] * feeds[k, 2]
    for k in range(forecast_at[u], forecast_at[u + 1]):
        force = values[int(forecasts[k, 2])]
        coming = 2.0 * force - last[k]
        last[k] = force
        inputs[int(forecasts[k, 4])] = ((values[int(forecasts[k, 0])] + values[int(forecasts[k, 1])] * coming
                                         * forecasts[k, 3]) * forecasts[k, 5])
    n = step_inputs[u]
    if n == 0:
        return 0
    first = in_at[u]
    return _get_or_set(calls[u, 1], calls[u, 0], in_vrs[first:].ctypes.data, n, inputs[first:].ctypes.data)


def _read(u, values, out_vrs, out_at, calls):
    first, n = out_at[u], out_at[u + 1] - out_at[u]
    if n == 0:
        return 0
    return _get_or_set(calls[u, 2], calls[u, 0], out_vrs[first:].ctypes.data, n, values[first:].ctypes.data)


def _steps(first, last, h, jacobi, calls, inputs, in_vrs, in_at, step_inputs, values, out_vrs, out_at, feeds,
           feed_at, forecasts, forecast_at, last_forces, record, failure) -> bool:
    """Steps first .. last - 1 (each from t = n h), values after step n into record[n + 1].
    On a status above warning: failure = (step, unit, call: 0 setReal, 1 doStep, 2 getReal,
    status) and False."""
    units = calls.shape[0]
    for n in range(first, last):
        t = n * h
        for phase in range(3 if jacobi else 1):
            for u in range(units):
                for call in range(3):
                    if jacobi and call != phase:
                        continue
                    if call == 0:
                        status = _write(u, inputs, in_vrs, in_at, step_inputs, values, feeds, feed_at, forecasts,
                                        forecast_at, last_forces, calls)
                    elif call == 1:
                        status = _do_step(calls[u, 3], calls[u, 0], t, h)
                    else:
                        status = _read(u, values, out_vrs, out_at, calls)
                    if status > 1:  # above fmi2Warning
                        failure[0], failure[1], failure[2], failure[3] = n, u, call, status
                        return False
        record[n + 1] = values
    return True


_write = numba.njit(_write, cache=True)
_read = numba.njit(_read, cache=True)
steps = numba.njit(_steps, cache=True)


def warm_up() -> None:
    """Compile the loop, or load it from numba's cache, before a run is timed: an empty plan
    of the same array types."""
    empty = np.zeros(0)
    at = np.zeros(1, dtype=np.int64)
    plan = Plan(np.zeros((0, 4), dtype=np.int64), empty, np.zeros(0, dtype=np.uint32), at, at[:0], empty,
                np.zeros(0, dtype=np.uint32), at, np.zeros((0, 3)), at, np.zeros((0, 6)), at, empty)
    run_steps(plan, 0, 1, 1.0, False, np.zeros((2, 0)))


def run_steps(plan: Plan, first: int, last: int, h: float, jacobi: bool, record: np.ndarray) -> tuple | None:
    """Steps first .. last - 1 on the plan's arrays; None, or (step, unit, call name, status)
    of the first call refused."""
    failure = np.zeros(4, dtype=np.int64)
    if steps(first, last, h, jacobi, plan.calls, plan.inputs, plan.in_vrs, plan.in_at, plan.step_inputs,
             plan.values, plan.out_vrs, plan.out_at, plan.feeds, plan.feed_at, plan.forecasts, plan.forecast_at,
             plan.last, record, failure):
        return None
    return int(failure[0]), int(failure[1]), ("setReal", "doStep", "getReal")[failure[2]], int(failure[3])
