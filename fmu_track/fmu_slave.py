"""The track FMU: a thin FMI 2.0 Co-Simulation skin over the convolution engine.

This file is the FMU's Python module.  `trackfmu build-track` copies it into the FMU's
resources under the FMU's own model identifier (all pythonfmu FMUs of a process share one
interpreter, so every module name must be unique per FMU), next to the engine
(convolution.py, loaded under a name derived from the same identifier), the kernel tables
and the variable list.  It holds no physics.  Every instance keeps its own state.
"""
import importlib.util
import json
import math
import re
import sys
from operator import itemgetter
from pathlib import Path

import numpy as np
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status

HERE = Path(__file__).parent
WHEEL_VARIABLE = re.compile(r"^wheel\[(\d+)\]\.(\w+)$")


def _reader(slots):
    """The values at these slots of a flat array's memoryview, as a tuple: getReal's values
    without numpy's indexing, which costs more than the read for a few values."""
    slots = [int(s) for s in slots]
    if len(slots) == 1:
        return lambda cells, slot=slots[0]: (cells[slot],)
    return itemgetter(*slots) if slots else (lambda cells: ())


def _engine(module_name: str, resources: Path):
    """The convolution module shipped with this FMU: the installed fmu_track.convolution
    when it is byte for byte the same (its compiled loop is then cached across runs,
    where a copy in a fresh folder compiles again), else the copy, under a unique name."""
    path = resources / f"{module_name}_convolution.py"
    try:
        from fmu_track import convolution
        if Path(convolution.__file__).read_bytes() == path.read_bytes():
            return convolution
    except (ImportError, OSError):
        pass
    name = f"{module_name}_convolution"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        sys.modules[name] = module
    return sys.modules[name]


LAZY_GROUPS = ("velocity", "rail", "sleepers")


def _lazy_group(name: str) -> str | None:
    """The group of outputs computed together on first read after a step, or None for the
    outputs every step computes (what the wheel-rail coupling reads)."""
    if name.endswith(".rail_velocity"):
        return "velocity"
    if name.startswith("rail["):
        return "rail"
    if name.startswith("sleeper["):
        return "sleepers"
    return None


class _Kernel:
    def __init__(self, path: Path):
        with np.load(path) as data:
            self.dt = float(data["dt"])
            self.spacing = float(data["spacing"])
            self.phases = data["phases"]
            self.offsets = data["offsets"]
            self.tables = {k[6:]: data[k] for k in data.files if k.startswith("table_")}


class _Scalars:
    """The variables that are not per wheel, by name, in their slots of the flat array."""

    def __init__(self, flat: np.ndarray, slots: dict):
        self.flat, self.slots = flat, slots

    def __getitem__(self, name: str) -> float:
        return float(self.flat[self.slots[name]])

    def __setitem__(self, name: str, value) -> None:
        self.flat[self.slots[name]] = value


class TrackFmu(Fmi2Slave):

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        resources = Path(self.resources) if self.resources else HERE
        name = type(self).__name__
        config = json.loads((resources / f"{name}_config.json").read_text())
        self.description = config["description"]
        self.author = "trackfmu"
        self.config = config
        self.kernel = _Kernel(resources / f"{name}_kernel.npz")
        self.engine = _engine(name, resources)
        self.n = config["wheels"]
        self.rail_points = np.array(config["rail_points"], float)
        self.sleepers = np.array(config["sleepers"], int) * self.kernel.spacing
        # Every variable has a slot in one flat array, the per-wheel fields as contiguous
        # runs (self.wheel[field], a view), so a step reads and writes them whole and a
        # getReal or setReal of many variables is one indexing.
        specs = config["variables"]
        fields = list(dict.fromkeys(m[2] for m in map(WHEEL_VARIABLE.match, (v["name"] for v in specs)) if m))
        self._flat = np.zeros(len(fields) * self.n + len(specs))
        self.wheel = {f: self._flat[k * self.n:(k + 1) * self.n] for k, f in enumerate(fields)}
        slots, scalars = [], {}
        for spec in specs:
            wheel = WHEEL_VARIABLE.match(spec["name"])
            if wheel:
                slot = fields.index(wheel[2]) * self.n + int(wheel[1]) - 1
            else:
                slot = scalars[spec["name"]] = len(fields) * self.n + len(scalars)
            slots.append(slot)
            self._flat[slot] = spec["start"] if spec["start"] is not None else 0.0
            self.register_variable(Real(
                spec["name"], causality=getattr(Fmi2Causality, spec["causality"]),
                variability=getattr(Fmi2Variability, spec["variability"]),
                description=spec["description"], start=spec["start"],
                getter=self._getter(spec["name"], slot),
                setter=None if spec["causality"] == "output" else self._setter(slot),
            ), nested=False)
        self.values = _Scalars(self._flat, scalars)
        self._cells = memoryview(self._flat)  # what getReal reads
        self._slot = np.zeros(max(self.vars) + 1, dtype=np.int64)  # by value reference
        for vr, slot in zip(self.vars, slots):  # self.vars is in the order of registration
            self._slot[vr] = slot
        self._groups = {vr: _lazy_group(var.name) for vr, var in self.vars.items()}
        self._plans = {}  # per tuple of value references read: their slots and lazy groups
        self._writes = {}  # per tuple of value references set: their slots, and whether a parameter is among them
        self._parameters = {vr for vr, var in self.vars.items() if var.causality == Fmi2Causality.parameter}
        self.failed = False
        self._running = False  # initialisation has ended
        # The multirate levels were worked out when the FMU was built (seconds for a soil kernel).
        self.defects = config.get("defects", [])
        if self.defects:
            # Overridden supports are fixed sources on the periodic kernels.
            self.conv = self.engine.WithDefects(self.kernel, _Kernel(resources / f"{name}_defects.npz"), self.defects,
                                                self.n, plan=config.get("multirate"),
                                                fixed_plan=config.get("defects_multirate"))
        else:
            self.conv = self.engine.Convolution(self.kernel, self.n, plan=config.get("multirate"))
        self.engine.warm_up(self.n)  # compile now, not in the master's first steps
        self.kernel.tables.clear()  # the convolution holds its own (padded) copy: soil kernels are large
        self._stale = set()
        self._at = np.zeros(self.n)
        self._dt, self._position = self.kernel.dt, self.wheel["position"]  # read by every doStep
        self._advance = None  # the compiled step on the variables in place, once initialisation has ended
        self._bounds = (config["track_start"], config["track_end"])
        self._past = []  # the wheels' last three positions
        self._initialising = self._settled = False
        self._warned = False  # about a speed above the multirate tail's, once
        self.delay = 0  # steps the force inputs arrive late: 1 under a Jacobi master
        self._lead = 0  # steps from the newest force to the time of the rail outputs

    def get_real(self, vrs):
        if self._initialising and not self._settled:
            self._settle(final=False)
        key = tuple(vrs)
        plan = self._plans.get(key)
        if plan is None:
            groups = {self._groups[vr] for vr in key} - {None}
            plan = self._plans[key] = (_reader(self._slot[list(key)]), groups)
        read, groups = plan
        if groups and not self._stale.isdisjoint(groups):
            for group in groups & self._stale:
                self._fresh(group)
        return list(read(self._cells))

    def set_real(self, vrs, values):
        key = tuple(vrs)
        plan = self._writes.get(key)
        if plan is None:
            plan = self._writes[key] = (self._slot[list(key)], not self._parameters.isdisjoint(key))
        slots, parameters = plan
        if parameters and self._running:
            names = [self.vars[vr].name for vr in vrs if vr in self._parameters]
            # pythonfmu turns an exception here into fmi2Fatal: the value is refused, the
            # error logged, and every later doStep refused (fmi2Discard).
            self._fail(f"setReal of {', '.join(names)}: parameters are fixed once initialisation has ended")
            return
        self._flat[slots] = values
        if self._initialising:
            self._settled = False

    def enter_initialization_mode(self):
        self._initialising, self._settled = True, False

    def exit_initialization_mode(self):
        self._initialising = False
        self._running = True
        self._settle(final=True)

    def terminate(self):
        # The worker thread of the compiled step ends with the run (see _bind).
        self._advance = None
        self.conv.close()

    def _settle(self, final: bool):
        """The state and outputs of the start from the parameters and inputs set so far.  A
        master may read the outputs during initialisation (libcosim does) while it is still
        setting values, so a problem found then is reported only when initialisation ends."""
        self._settled = True
        problem = self._guarded("initialization", self._initial_state)
        if problem and final:
            self._fail(problem)

    def _getter(self, key, slot):
        group = _lazy_group(key)

        def read():
            if group in self._stale:
                self._fresh(group)
            return float(self._flat[slot])
        return read

    def _setter(self, slot):
        def write(value):
            self._flat[slot] = value
        return write

    def _fresh(self, group: str) -> None:
        """Outputs the coupling does not need are summed only when someone reads them; a
        failure is logged and leaves them NaN."""
        self._stale.discard(group)
        if self._guarded(f"outputs {group}", self._refresh, group) is False:
            self._flat[[self._slot[vr] for vr, g in self._groups.items() if g == group]] = math.nan

    def _guarded(self, what: str, f, *args):
        """Run f; an exception is logged and the FMU stops, never reaching the host."""
        try:
            return f(*args)
        except Exception as error:
            return self._fail(f"{what}: {type(error).__name__}: {error}")

    def _fail(self, message: str) -> bool:
        # pythonfmu turns an exception in initialisation into fmi2Fatal, so nothing is
        # raised: the error is logged and every later doStep is refused (fmi2Discard).
        self.failed = True
        self._advance = None
        self.log(message, Fmi2Status.error)
        return False

    def _check(self, force, position) -> str | None:
        start, end = self._bounds
        bad_force = ~np.isfinite(force)
        outside = ~((position >= start) & (position <= end))
        if bad_force.any():
            i = int(np.argmax(bad_force))
            return f"wheel[{i + 1}].force = {force[i]!r}: must be a finite number of newtons"
        if outside.any():
            i = int(np.argmax(outside))
            return (f"wheel[{i + 1}].position = {position[i]!r} m: outside the modelled track "
                    f"[{start:g}, {end:g}] m")
        return None

    def _initial_state(self) -> str | None:
        """Preload the track and set the outputs of the start; returns the problem if the
        values set so far do not allow it."""
        self._advance = None
        if self.failed:
            return None
        force, position = self.wheel["preload_force"].copy(), self.wheel["position"].copy()
        problem = self._check(force, position) or self._check(self.wheel["force"], position)
        if problem:
            return problem
        speed = self.values["preload_speed"]
        if not (math.isfinite(speed) and speed >= 0):
            return f"preload_speed = {speed!r} m/s: must be a finite speed >= 0"
        if speed > self._top_speed():
            self._warn_speed(f"preload_speed = {speed:g} m/s", speed)
        delay = self.values["input_delay"]
        if delay not in (0.0, 1.0):
            return (f"input_delay = {delay!r}: must be 0 (Gauss-Seidel master, the vehicle first) "
                    "or 1 (Jacobi master: every force arrives one step late)")
        self.delay = int(delay)
        self.conv.clear()
        dt = self.kernel.dt
        if np.any(force != 0):
            # The static loads have been moving at preload_speed for the whole memory: the
            # track starts in their steady state instead of ringing from a sudden load.
            # Under a Jacobi master the first step brings the force of the step before t = 0.
            # With defects their fixed forces settle first, over a memory of their own.
            history = 2 * self.conv.lags if self.defects else self.conv.lags
            for m in range(history, 0, -1):
                self.conv.push(force, position - speed * (m - 0.5 + self.delay) * dt)
        self._past = [position - 2 * speed * dt, position - speed * dt]
        self._outputs(position, start=True)
        self._bind()
        return None

    def _bind(self) -> None:
        """The quick path of do_step, where it can be taken (compiled sums, a Gauss-Seidel
        master); it leaves to the long way a step faster than the multirate sum is set up
        for, until that has been warned of.  It sums ahead on a worker thread where the
        process has a processor for one (worker_default); terminate ends it."""
        self._advance = None
        if self.conv.compiled and not self.delay and not self.failed:
            w = self.wheel
            self._advance = self.conv.advancer(w["force"], w["position"], w["rail_displacement"],
                                               w["rail_free_displacement"], *self._bounds, self._top_speed(),
                                               ahead_thread=self.conv.threaded or self.engine.worker_default())

    def _top_speed(self) -> float:
        """The speed (m/s) above which a train is warned of, once: the multirate sum's."""
        return math.inf if self._warned else self.conv.top_speed

    def _warn_speed(self, what: str, speed: float) -> None:
        top = self.conv.top_speed
        self._warned = True
        self.log(f"{what} is above the {top:g} m/s this track FMU's multirate sum was set up for: its error bound "
                 f"grows as the square of the speed, {(speed / top) ** 2:.3g} times the 1e-3 of the peak it keeps "
                 "up to that speed", Fmi2Status.warning)

    def _outputs(self, position, start: bool = False):
        u, free = self.wheel["rail_displacement"], self.wheel["rail_free_displacement"]
        if self.delay:
            # Under a Jacobi master the newest force ends where the step begins (at t = 0,
            # a step before it): the rail outputs are those of the step's start, and the
            # free displacement, where each wheel will be at the end of the vehicle's next
            # step (extrapolated from its last positions, exact for constant acceleration),
            # leaves out the two forces still to come.  The first step brings the
            # positions of t = 0 again.
            x0, x1, x2 = self._past[-2:] + [position.copy()]
            if not start:
                self._past = [x0, x1, x2]
            self._lead = 1 if start else 0
            ahead_at = 3 * x2 - 3 * x1 + x0 if start else 6 * x2 - 8 * x1 + 3 * x0
            u[:] = self.conv.response("displacement", position, self._lead)
            free[:] = self.conv.response("displacement", ahead_at, ahead=2)
        elif start:
            self.conv.start(self._past, position, u, free)
        self._at[:] = position
        self._stale = set(LAZY_GROUPS)

    def _refresh(self, group: str) -> bool:
        lead = self._lead
        if group == "velocity":
            self.wheel["rail_velocity"][:] = self.conv.response("velocity", self._at, lead)
        elif group == "rail":
            for k, value in enumerate(self.conv.response("displacement", self.rail_points, lead), 1):
                self.values[f"rail[{k}].displacement"] = float(value)
        else:
            fields = ("displacement", "acceleration", "subgrade_force")
            tables = [("sleeper_displacement", lead), ("sleeper_acceleration", lead), ("subgrade_force", lead)]
            for field, values in zip(fields, self.conv.responses(self.sleepers, tables)):
                for k, value in enumerate(values, 1):
                    self.values[f"sleeper[{k}].{field}"] = float(value)
        return True

    def do_step(self, current_time, step_size):
        # The path of every step: one compiled call from the inputs in place to the outputs
        # in place.  What it does not take (a Jacobi master, another step size, a bad
        # input) goes the long way, which says what is wrong.
        if self._advance is not None and step_size == self._dt:
            try:
                if self._advance():
                    self._at[:] = self._position
                    self._stale = set(LAZY_GROUPS)
                    return True
            except Exception as error:
                return self._fail(f"t = {current_time:.6g} s: {type(error).__name__}: {error}")
        if self.failed:
            return self._fail("the track FMU stopped after an earlier error; reset or instantiate it again")
        dt = self.kernel.dt
        if not (step_size > 0 and abs(step_size - dt) <= 1e-9 * dt):
            return self._fail(f"communication step {step_size!r} s: this track FMU was built for steps of "
                              f"exactly {dt!r} s (its kernels hold the force over one step)")
        force, position = self.wheel["force"], self.wheel["position"]
        # One quick test on the path every step takes; _check finds what is wrong.
        x = position.tolist()
        if not (all(map(math.isfinite, force.tolist())) and min(x) >= self._bounds[0] and max(x) <= self._bounds[1]):
            return self._fail(f"t = {current_time:.6g} s: {self._check(force, position)}")
        try:
            return self._step(force, position)
        except Exception as error:
            return self._fail(f"t = {current_time:.6g} s: {type(error).__name__}: {error}")

    def _step(self, force, position) -> bool:
        speed = float(np.abs(position - self._at).max()) / self.kernel.dt
        if speed > self._top_speed():
            self._warn_speed(f"a wheel moving at {speed:.5g} m/s", speed)
            self._bind()
        if self.delay:
            self.conv.push(force, position)
        else:
            self.conv.advance(force, position, self.wheel["rail_displacement"], self.wheel["rail_free_displacement"])
        self._outputs(position)
        return True
