"""The co-simulation master: loads FMI 2.0 Co-Simulation FMUs with fmpy, connects them as
a scenario says, steps them at a fixed communication step (Gauss-Seidel in the scenario's
order, or Jacobi) and records the chosen variables.

Initialisation: parameters are set, every FMU enters initialisation mode, all connections
are passed once (parameters of one FMU may come from another, for example the track's
instantaneous compliance to the vehicle), then the FMUs leave initialisation mode in the
reverse of the stepping order, each passing its outputs on as it does.  With the vehicle
stepping first, the track starts first: it takes the vehicle's static loads and wheel
positions, and the vehicle then settles on the deflected rail.
"""
import ctypes
import shutil
import time
from collections import deque
from ctypes import byref
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2Real, fmi2ValueReference,
                       fmi2Warning)
from fmpy.logging import addLoggerProxy

from .progress import progress
from .scenario import Scenario, ScenarioError
from .step_loop import Plan, run_steps, warm_up


STATUS = {2: "discard", 3: "error", 4: "fatal", 5: "pending"}


class RunError(RuntimeError):
    """An FMU refused a call; the message carries what the FMU logged."""


@dataclass
class RunResult:
    scenario: Scenario
    time: np.ndarray
    names: list[str]
    values: np.ndarray  # (n_steps + 1, n_recorded)
    wall_s: float
    warnings: list = field(default_factory=list)  # what the FMUs logged as warnings

    def column(self, fmu: str, variable: str) -> np.ndarray:
        return self.values[:, self.names.index(f"{fmu}.{variable}")]

    def summary(self) -> dict:
        s = self.scenario
        forces = [self.column(*r) for r in s.contact_forces]
        deflections = [self.column(*r) for r in s.rail_deflections]
        return {
            "scenario": s.name,
            "algorithm": s.algorithm,
            "step_s": s.step,
            "duration_s": s.duration,
            "steps": s.steps,
            "peak_contact_force_kn": float(max(f.max() for f in forces) / 1e3) if forces else None,
            "min_contact_force_kn": float(min(f.min() for f in forces) / 1e3) if forces else None,
            "peak_rail_deflection_mm": float(max(d.max() for d in deflections) * 1e3) if deflections else None,
            "wall_s": round(self.wall_s, 3),
            "real_time_factor": round(self.wall_s / s.duration, 3),
            "fmu_warnings": list(self.warnings),
        }


class _Unit:
    """One FMU instance and its variables by name."""

    def __init__(self, name: str, path: Path, log: "_Log"):
        if not path.exists():
            raise ScenarioError(f"FMU '{name}': no such file {path}")
        self.name = name
        self.md = read_model_description(str(path))
        if self.md.coSimulation is None:
            raise ScenarioError(f"FMU '{name}' ({path}): not a Co-Simulation FMU")
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.dir = extract(str(path))
        self.log = log
        _SINKS[name] = log
        _register_logger()
        self.slave = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                               modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.slave.instantiate(callbacks=_CALLBACKS, loggingOn=True)
        self.started = False

    def vr(self, variable: str, causalities) -> int:
        v = self.variables.get(variable)
        if v is None:
            close = [n for n in self.variables if n.split("[")[0] == variable.split("[")[0]][:5]
            hint = f"; similar: {', '.join(close)}" if close else ""
            raise ScenarioError(f"FMU '{self.name}' has no variable '{variable}'{hint}")
        if causalities and v.causality not in causalities:
            raise ScenarioError(f"'{self.name}.{variable}' is a {v.causality}; here it must be {' or '.join(causalities)}")
        return v.valueReference

    def call(self, what: str, f, *args):
        try:
            return f(*args)
        except Exception as error:
            raise RunError(f"FMU '{self.name}' failed in {what}: {error} ({_last_messages(self.log)})") from None


# fmpy's logger proxy forwards the log of every FMU in the process to one callback, the last
# one registered.  The master's lives as long as the process: a callback freed with its run
# would be called by any later FMU that logs, ours or anyone's, and take the process down.
# It gives each message to the log of the run whose FMU (by the instance name, which the
# scenario gives) sent it, and prints the others.
_SINKS: dict = {}


def _logger(component, instance, status, category, message):
    who = instance.decode(errors="replace") if isinstance(instance, bytes) else str(instance)
    text = message.decode(errors="replace") if isinstance(message, bytes) else str(message)
    sink = _SINKS.get(who)
    if sink is None:
        print(f"[{STATUS.get(status, 'ok' if status == 0 else 'warning')}] {who}: {text}")
    else:
        sink.append((who, status, text))


_LOGGER = fmi2CallbackLoggerTYPE(_logger)
_CALLBACKS = fmi2CallbackFunctions()
_CALLBACKS.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
_CALLBACKS.freeMemory = fmi2CallbackFreeMemoryTYPE(free)


def _register_logger() -> None:
    """Make the master's logger the proxy's target again (another may have been registered
    since); the proxy replaces the callbacks' logger with itself, so ours goes back first."""
    _CALLBACKS.logger = _LOGGER
    addLoggerProxy(byref(_CALLBACKS))


class _Log:
    """What the FMUs log, bounded: an FMU that logs every step must not fill the memory.
    The last KEEP messages (for error reports) and the first WARNINGS warnings (for the
    result), with a count of the warnings beyond them."""

    KEEP = 1000
    WARNINGS = 100

    def __init__(self):
        self.recent = deque(maxlen=self.KEEP)  # (instance, status, message)
        self.warnings: list[str] = []
        self.more_warnings = 0

    def append(self, entry: tuple) -> None:
        self.recent.append(entry)
        who, status, text = entry
        if status == fmi2Warning:
            if len(self.warnings) < self.WARNINGS:
                self.warnings.append(f"{who}: {text}")
            else:
                self.more_warnings += 1

    def warnings_kept(self) -> list[str]:
        more = [f"(and {self.more_warnings} more warnings)"] if self.more_warnings else []
        return self.warnings + more


def _last_messages(log: _Log) -> str:
    """The last three messages the FMUs logged, for an error report."""
    return "; ".join(f"{who}: {text}" for who, _, text in list(log.recent)[-3:]) or "no message"


def _prepare(scenario: Scenario, log: "_Log") -> dict:
    units = {}
    try:
        for entry in scenario.fmus:
            units[entry.name] = _Unit(entry.name, entry.path, log)
        _check(scenario, units)
    except BaseException:
        _free(units)
        raise
    return units


def _free(units: dict) -> None:
    for u in units.values():
        # fmi2Terminate is only allowed once initialisation has begun.
        calls = ([u.slave.terminate] if u.started else []) + [u.slave.freeInstance]
        for f in calls:
            try:
                f()
            except Exception:  # an FMU that already failed may refuse; free the rest
                pass
        shutil.rmtree(u.dir, ignore_errors=True)


def _check(scenario: Scenario, units: dict) -> None:
    for entry in scenario.fmus:
        for key in entry.parameters:
            units[entry.name].vr(key, ("parameter",))
    for c in scenario.connections:
        units[c.source[0]].vr(c.source[1], ("output", "parameter", "calculatedParameter"))
        units[c.target[0]].vr(c.target[1], ("input", "parameter"))
    for r in scenario.record + scenario.contact_forces + scenario.rail_deflections:
        units[r[0]].vr(r[1], ())
    for r in scenario.rail_inputs:
        units[r.free[0]].vr(r.free[1], ("output",))
        units[r.compliance[0]].vr(r.compliance[1], ("output", "parameter", "calculatedParameter"))
        units[r.force[0]].vr(r.force[1], ("output",))
        units[r.target[0]].vr(r.target[1], ("input",))


class _Exchange:
    """What one FMU reads and writes every step, in ctypes arrays made once; initialisation
    calls the FMU's C functions on them directly, and the step loop (cosim.step_loop) takes
    them over."""

    def __init__(self, unit: _Unit, read_vrs: list[int], write_vrs: list[int], step_inputs: int):
        self.unit = unit
        self.component = unit.slave.component
        self._get, self._set = unit.slave.dll.fmi2GetReal, unit.slave.dll.fmi2SetReal
        self.read_vrs, self.write_vrs = read_vrs, write_vrs
        self._read_vr = (fmi2ValueReference * len(read_vrs))(*read_vrs)
        self._read = (fmi2Real * len(read_vrs))()
        self._write_vr = (fmi2ValueReference * len(write_vrs))(*write_vrs)
        self._write = (fmi2Real * len(write_vrs))()
        # numpy views of the buffers: a read lands in `values` with no copy.
        self.values = np.ctypeslib.as_array(self._read) if read_vrs else np.zeros(0)
        self.inputs = np.ctypeslib.as_array(self._write) if write_vrs else np.zeros(0)
        self._n_read = len(read_vrs)
        # The first `step_inputs` written are inputs, passed every step; the rest are
        # parameters, which FMI allows to be set only up to the end of initialisation.
        self.step_inputs = step_inputs
        self.initialising = True
        self.feeds = []  # (source exchange, source indices, input indices, scales)
        self.init_feeds = []  # the same, into parameters
        self.forecasts = []  # _Forecast, after the feeds

    def refused(self, what: str, status: int) -> None:
        if status > fmi2Warning:
            raise RunError(f"FMU '{self.unit.name}' failed in {what}: status {STATUS.get(status, status)} "
                           f"({_last_messages(self.unit.log)})")

    def read(self) -> None:
        if self._n_read:
            status = self._get(self.component, self._read_vr, self._n_read, self._read)
            if status > fmi2Warning:
                self.refused("getReal", status)

    def connect(self, source: "_Exchange", at: np.ndarray, to: np.ndarray, scale: np.ndarray) -> None:
        """Feed source.values[at] * scale into inputs[to] before every write (into the
        parameters among them during initialisation only)."""
        step = to < self.step_inputs
        if np.any(~step):
            self.init_feeds.append((source, at[~step], to[~step], scale[~step]))
        if np.any(step):
            self.feeds.append((source, at[step], to[step], scale[step]))

    def write(self) -> None:
        if len(self.inputs):
            for source, at, to, scale in self.feeds:
                self.inputs[to] = source.values[at] * scale
            if self.initialising:
                for source, at, to, scale in self.init_feeds:
                    self.inputs[to] = source.values[at] * scale
            for forecast in self.forecasts:
                forecast.apply(self.inputs)
            n = len(self.inputs) if self.initialising else self.step_inputs
            if n:
                status = self._set(self.component, self._write_vr, n, self._write)
                if status > fmi2Warning:
                    self.refused("setReal", status)


class _Forecast:
    """Rail inputs (scenario [[rail_input]]) of one vehicle from one track: before the
    vehicle steps, the rail displacement under each wheel at the end of the step is the
    track's free displacement plus its instantaneous compliance times the force the vehicle
    will put on the rail over the step, forecast from its last two forces
    (2 F_n-1 - F_n-2, exact for a force changing linearly)."""

    def __init__(self, track: _Exchange, free_at, compliance_at, vehicle: _Exchange, force_at, force_scale, to,
                 scale):
        self.track, self.vehicle = track, vehicle
        self.free_at, self.compliance_at, self.force_at = free_at, compliance_at, force_at
        self.force_scale, self.to, self.scale = force_scale, to, scale
        self.last = None  # the force before the newest, once the run has started

    def start(self) -> None:
        self.last = self.vehicle.values[self.force_at].copy()

    def apply(self, inputs) -> None:
        force = self.vehicle.values[self.force_at]
        if self.last is None:  # initialisation: the vehicle settles under its own force
            coming = force
        else:
            coming = 2 * force - self.last
            self.last = force.copy()
        compliance = self.track.values[self.compliance_at]
        inputs[self.to] = (self.track.values[self.free_at] + compliance * coming * self.force_scale) * self.scale


def _step_plan(order: list, forecasts: list) -> Plan:
    """The compiled loop's arrays, the FMUs in stepping order, from their state at the end
    of initialisation."""
    def offsets(sizes):
        return np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)

    in_at, out_at = offsets([e.inputs.size for e in order]), offsets([e.values.size for e in order])
    where = {id(e): u for u, e in enumerate(order)}
    feeds, forecast_rows, last, feed_at, forecast_at = [], [], [], [0], [0]
    for u, e in enumerate(order):
        for source, at, to, scale in e.feeds:
            feeds += zip(out_at[where[id(source)]] + at, in_at[u] + to, scale)
        feed_at.append(len(feeds))
        for f in e.forecasts:
            track, vehicle = out_at[where[id(f.track)]], out_at[where[id(f.vehicle)]]
            forecast_rows += zip(track + f.free_at, track + f.compliance_at, vehicle + f.force_at, f.force_scale,
                                 in_at[u] + f.to, f.scale)
            last += list(f.last)
        forecast_at.append(len(forecast_rows))
    calls = [[e.component] + [ctypes.cast(getattr(e.unit.slave.dll, name), ctypes.c_void_p).value
                                         for name in ("fmi2SetReal", "fmi2GetReal", "fmi2DoStep")] for e in order]
    return Plan(np.array(calls, dtype=np.int64), np.concatenate([e.inputs for e in order]),
                np.array([vr for e in order for vr in e.write_vrs], dtype=np.uint32), in_at,
                np.array([e.step_inputs for e in order], dtype=np.int64),
                np.concatenate([e.values for e in order]),
                np.array([vr for e in order for vr in e.read_vrs], dtype=np.uint32), out_at,
                np.array(feeds, float).reshape(-1, 3), np.array(feed_at, dtype=np.int64),
                np.array(forecast_rows, float).reshape(-1, 6), np.array(forecast_at, dtype=np.int64),
                np.array(last, float))


def run(scenario: Scenario, show_progress: bool = True) -> RunResult:
    """Run the scenario; the FMUs are freed whatever happens."""
    warm_up()  # the compiled step loop, before the run's clock starts
    log = _Log()
    units = _prepare(scenario, log)
    try:
        return _run(scenario, units, log, show_progress)
    finally:
        _free(units)


def _run(scenario: Scenario, units: dict, log: "_Log", show_progress: bool) -> RunResult:
    recorded = list(dict.fromkeys(scenario.record + scenario.contact_forces + scenario.rail_deflections))
    names = [f"{f}.{v}" for f, v in recorded]
    # Per FMU: the variables it gives for connections and records, and the inputs it takes.
    reads = {n: [] for n in units}
    for c in scenario.connections:
        reads[c.source[0]].append(c.source[1])
    for f, v in recorded:
        reads[f].append(v)
    for r in scenario.rail_inputs:
        for f, v in (r.free, r.compliance, r.force):
            reads[f].append(v)
    reads = {n: list(dict.fromkeys(v)) for n, v in reads.items()}
    targets = [c.target for c in scenario.connections] + [r.target for r in scenario.rail_inputs]
    writes = {n: list(dict.fromkeys(v for f, v in targets if f == n)) for n in units}
    # Inputs first, then the parameters that are set during initialisation only.
    writes = {n: sorted(v, key=lambda name, n=n: units[n].variables[name].causality == "parameter")
              for n, v in writes.items()}
    io = {n: _Exchange(units[n], [units[n].vr(v, ()) for v in reads[n]], [units[n].vr(v, ()) for v in writes[n]],
                       sum(units[n].variables[v].causality != "parameter" for v in writes[n]))
          for n in units}
    for target in units:
        for source in units:
            links = [c for c in scenario.connections if c.target[0] == target and c.source[0] == source]
            if links:
                io[target].connect(io[source], np.array([reads[source].index(c.source[1]) for c in links]),
                                   np.array([writes[target].index(c.target[1]) for c in links]),
                                   np.array([c.scale for c in links], float))
    forecasts = []
    for pair in dict.fromkeys((r.free[0], r.target[0]) for r in scenario.rail_inputs):
        group = [r for r in scenario.rail_inputs if (r.free[0], r.target[0]) == pair]
        track, vehicle = pair
        forecast = _Forecast(io[track], np.array([reads[track].index(r.free[1]) for r in group]),
                             np.array([reads[track].index(r.compliance[1]) for r in group]), io[vehicle],
                             np.array([reads[vehicle].index(r.force[1]) for r in group]),
                             np.array([r.force_scale for r in group], float),
                             np.array([writes[vehicle].index(r.target[1]) for r in group]),
                             np.array([r.scale for r in group], float))
        io[vehicle].forecasts.append(forecast)
        forecasts.append(forecast)
    start = time.perf_counter()
    for entry in scenario.fmus:
        u = units[entry.name]
        u.call("setupExperiment", u.slave.setupExperiment, None, 0.0)
        if entry.parameters:
            vrs = [u.vr(k, ()) for k in entry.parameters]
            u.call("setReal", u.slave.setReal, vrs, list(entry.parameters.values()))
    for name in scenario.order:
        units[name].started = True
        units[name].call("enterInitializationMode", units[name].slave.enterInitializationMode)
    for name in units:
        io[name].read()
    for name in units:
        io[name].write()
    for name in reversed(scenario.order):
        io[name].write()
        units[name].call("exitInitializationMode", units[name].slave.exitInitializationMode)
        io[name].read()
    for forecast in forecasts:
        forecast.start()
    for exchange in io.values():
        exchange.initialising = False

    # The steps: the compiled loop on flat arrays of every FMU's inputs and outputs, every
    # value read kept, one row a step; the recorded columns are picked out at the end.
    order = [io[name] for name in scenario.order]
    plan = _step_plan(order, forecasts)
    steps = scenario.steps
    record = np.empty((steps + 1, plan.values.size))
    record[0] = plan.values
    chunk = max(1, steps // 200)  # a few hundred calls of the loop, between them the progress bar
    for first in progress(range(0, steps, chunk), f"{scenario.name}: co-simulation", show_progress, chunk, steps):
        failure = run_steps(plan, first, min(first + chunk, steps), scenario.step,
                            scenario.algorithm == "jacobi", record)
        if failure:
            n, u, call, status = failure
            order[u].refused(f"doStep at t = {n * scenario.step:.6g} s" if call == "doStep" else call, status)
    columns = [int(plan.out_at[scenario.order.index(f)]) + reads[f].index(v) for f, v in recorded]
    wall = time.perf_counter() - start
    out = record[:, columns]
    warnings = log.warnings_kept()  # errors stop the run
    return RunResult(scenario, np.arange(steps + 1) * scenario.step, names, out, wall, warnings)
