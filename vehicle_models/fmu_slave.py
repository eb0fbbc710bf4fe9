"""The vehicle FMU: a thin FMI 2.0 Co-Simulation skin over vehicle_models.dynamics.

`trackfmu build-vehicle` copies this file into the FMU's resources under the FMU's own
model identifier, with the vehicle library as a package named after the same identifier
(all pythonfmu FMUs of a process share one interpreter), the vehicle's parameters and the
rail irregularity.  It holds no physics.  Every instance keeps its own state.
"""
import importlib
import json
import math
import re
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


def _engine(name: str, resources: Path, modules):
    """The vehicle library this FMU was built with: the installed vehicle_models when its
    modules are byte for byte the ones shipped (its compiled loops are then cached across
    runs, where a copy in a fresh folder compiles again), else the shipped copy."""
    shipped = resources / f"{name}_engine"
    try:
        import vehicle_models
        installed = Path(vehicle_models.__file__).parent
        if all((installed / f"{m}.py").read_bytes() == (shipped / f"{m}.py").read_bytes() for m in modules):
            for m in modules:
                importlib.import_module(f"vehicle_models.{m}")
            return vehicle_models
    except (ImportError, OSError):
        pass
    return importlib.import_module(f"{name}_engine")


class _Scalars:
    """The variables that are not per wheel, by name, in their slots of the flat array."""

    def __init__(self, flat: np.ndarray, slots: dict):
        self.flat, self.slots = flat, slots

    def __getitem__(self, name: str) -> float:
        return float(self.flat[self.slots[name]])

    def __setitem__(self, name: str, value) -> None:
        self.flat[self.slots[name]] = value


class VehicleFmu(Fmi2Slave):

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        resources = Path(self.resources) if self.resources else HERE
        name = type(self).__name__
        config = json.loads((resources / f"{name}_config.json").read_text())
        self.description = config["description"]
        self.author = "trackfmu"
        self.lib = _engine(name, resources, config["engine_modules"])
        self.lib.compiled.warm_up()  # compile now, not in the master's first steps
        self.vehicle = self.lib.vehicle.Vehicle(**config["vehicle"])
        profile = config.get("irregularity")
        self.profile = None
        if profile:
            self.profile = self.lib.irregularity.Irregularity(np.array(profile["x"]), np.array(profile["r"]), profile["source"])
        self.dynamics = None
        self.start_rail = np.zeros(4)
        self.failed = False
        self._initialising = self._settled = False
        # Every variable has a slot in one flat array, the per-wheel fields as contiguous
        # runs (self.wheel[field], a view), so a step reads and writes them whole and a
        # getReal or setReal of many variables is one indexing.
        specs = config["variables"]
        fields = list(dict.fromkeys(m[2] for m in map(WHEEL_VARIABLE.match, (v["name"] for v in specs)) if m))
        self._flat = np.zeros(4 * len(fields) + len(specs))
        self._wheel_slot = {f: 4 * k for k, f in enumerate(fields)}
        self.wheel = {f: self._flat[4 * k:4 * (k + 1)] for k, f in enumerate(fields)}
        slots, scalars = [], {}
        for spec in specs:
            wheel = WHEEL_VARIABLE.match(spec["name"])
            if wheel:
                slot = 4 * fields.index(wheel[2]) + int(wheel[1]) - 1
            else:
                slot = scalars[spec["name"]] = 4 * len(fields) + len(scalars)
            slots.append(slot)
            self._flat[slot] = spec["start"] if spec["start"] is not None else 0.0
            self.register_variable(Real(
                spec["name"], causality=getattr(Fmi2Causality, spec["causality"]),
                variability=getattr(Fmi2Variability, spec["variability"]),
                description=spec["description"], start=spec["start"],
                getter=self._getter(slot), setter=None if spec["causality"] == "output" else self._setter(slot),
            ), nested=False)
        self.values = _Scalars(self._flat, scalars)
        self._cells = memoryview(self._flat)  # what getReal reads
        self._slot = np.zeros(max(self.vars) + 1, dtype=np.int64)  # by value reference
        for vr, slot in zip(self.vars, slots):  # self.vars is in the order of registration
            self._slot[vr] = slot
        self._plans = {}  # per tuple of value references read: their slots
        self._writes = {}  # per tuple of value references set: their slots, and whether a parameter is among them
        self._parameters = {vr for vr, var in self.vars.items() if var.causality == Fmi2Causality.parameter}
        self._running = False  # initialisation has ended
        self._quick = False  # do_step's quick path is open (from the end of initialisation)
        self._stepper = None  # that path: the compiled step from the inputs' slots to the outputs'
        self._dt = None  # the step size it was bound for

    def get_real(self, vrs):
        if self._initialising and not self._settled:
            self._guarded("initialization", self._settle, False)
        key = tuple(vrs)
        read = self._plans.get(key)
        if read is None:
            read = self._plans[key] = _reader(self._slot[list(key)])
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

    def _getter(self, slot):
        return lambda: float(self._flat[slot])

    def _setter(self, slot):
        def write(value):
            self._flat[slot] = value
        return write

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
        self._quick = False
        self.log(message, Fmi2Status.error)
        return False

    def _roughness(self):
        """The irregularity the wheels meet, from the parameters as they stand (None for a
        smooth rail): a RailIrregularity, which the compiled step evaluates itself."""
        v = self.values
        scale, amplitude = v["irregularity_scale"], v["roughness_amplitude"]
        profile = self.profile if self.profile is not None and scale != 0 else None
        if profile is None and amplitude == 0:
            return None
        return self.lib.irregularity.RailIrregularity(profile, scale, amplitude, v["roughness_wavelength"])

    def _parameters_problem(self) -> str | None:
        v = self.values
        for key in ("x0", "speed", "acceleration", "track_compliance", "track_compliance_2", "contact_coefficient",
                    "irregularity_scale", "roughness_amplitude", "roughness_wavelength"):
            if not math.isfinite(v[key]):
                return f"{key} = {v[key]!r}: must be a finite number"
        if v["input_delay"] not in (0.0, 1.0):
            return (f"input_delay = {v['input_delay']!r}: must be 0 (Gauss-Seidel master, the vehicle first) "
                    "or 1 (Jacobi master: the track takes every force one step late)")
        if v["speed"] < 0:
            return f"speed = {v['speed']!r} m/s: must be >= 0"
        if v["track_compliance"] < 0:
            return f"track_compliance = {v['track_compliance']!r} m/N: must be >= 0"
        if v["contact_coefficient"] <= 0:
            return f"contact_coefficient = {v['contact_coefficient']!r} N/m^1.5: must be > 0"
        if v["roughness_wavelength"] <= 0:
            return f"roughness_wavelength = {v['roughness_wavelength']!r} m: must be > 0"
        return None

    def _dynamics(self, dt: float, t0: float = 0.0):
        lib, v = self.lib, self.values
        motion = lib.dynamics.Motion(v["x0"], v["speed"], v["acceleration"])
        return lib.dynamics.VehicleDynamics(self.vehicle, dt, motion, c_h=v["contact_coefficient"],
                                            irregularity=self._roughness(),
                                            compliance=v["track_compliance"], t0=t0)

    def enter_initialization_mode(self):
        self._initialising, self._settled = True, False

    def _settle(self, final: bool):
        """The outputs of the start from the parameters set so far.  A master may read them
        during initialisation (libcosim does) while it is still setting values, so a
        problem found then is reported only when initialisation ends."""
        self._settled = True
        problem = self._parameters_problem()
        if problem:
            if final:
                self._fail(problem)
            return
        # The step is not known before the first doStep; 1e-4 s until then.
        self.dynamics = self._dynamics(1e-4)
        static = self.dynamics.static_wheel_forces
        for field in ("static_force", "force", "contact_force"):
            self.wheel[field][:] = static
        self.wheel["position"][:] = self.dynamics.wheel_positions()
        self.wheel["irregularity"][:] = self.dynamics.irregularity_now()

    def _rail(self) -> np.ndarray:
        return self.wheel["rail_free_displacement"].copy()

    def exit_initialization_mode(self):
        self._initialising = False
        self._running = True
        self._guarded("exit initialization mode", self._exit_initialization_mode)

    def _exit_initialization_mode(self):
        self._settle(final=True)
        if self.failed:
            return
        rail = self._rail()
        if not np.all(np.isfinite(rail)):
            problem = f"wheel rail_free_displacement inputs {rail.tolist()}: must be finite numbers of metres"
            self._fail(problem)
            return
        # Settle on the rail as it will be under the static loads: the free displacement
        # leaves out the force of the coming step, which the instantaneous compliance adds
        # (at equilibrium each wheel carries its static load).
        rail = rail + self.values["track_compliance"] * self.dynamics.static_wheel_forces
        if self.values["input_delay"]:  # as in each step: the track has not taken the last force
            rail = rail + self.values["track_compliance_2"] * self.wheel["force"]
        self.start_rail = rail
        self.dynamics.equilibrate(rail)
        self._out = self._output_map()
        self._outputs()
        # Every step from here on can take the quick path of do_step.
        self._quick = not self.values["input_delay"]
        self._bind()

    def _bind(self) -> None:
        self._stepper = self.dynamics.stepper(self.wheel["rail_free_displacement"], self._flat, *self._out)
        self._dt = self.dynamics.dt

    def _output_map(self):
        """(slots in the flat array, entries of the vehicle's state vector) of every output a
        step sets, so that a step sets them in one indexing."""
        state = self.lib.compiled.STATE
        scalars = {"car_body.displacement": ("q", 0), "car_body.acceleration": ("qdd", 0),
                   "car_body.pitch_acceleration": ("qdd", 1), "bogie[1].acceleration": ("qdd", 2),
                   "bogie[2].acceleration": ("qdd", 4)}
        wheels = {"force": ("held", 0), "contact_force": ("p", 0), "displacement": ("q", 6), "position": ("x", 0),
                  "irregularity": ("r", 0)}
        slots, entries = [], []
        for name, (part, k) in scalars.items():
            slots.append(self.values.slots[name])
            entries.append(state[part].start + k)
        for field, (part, k) in wheels.items():
            first = self._wheel_slot[field]
            slots += range(first, first + 4)
            entries += range(state[part].start + k, state[part].start + k + 4)
        return np.array(slots), np.array(entries)

    def _outputs(self):
        self.dynamics.write_state(self._flat, *self._out)

    def do_step(self, current_time, step_size):
        # The path of every step: the compiled step from the inputs' slots to the outputs'.
        # Anything it does not take (a Jacobi master, a new step size, bad inputs, a contact
        # it did not converge) goes the long way, which says what is wrong.
        if self._quick and step_size == self._dt and self._stepper is not None:
            try:
                if self._stepper():
                    return True
            except Exception as error:
                return self._fail(f"t = {current_time:.6g} s: {type(error).__name__}: {error}")
        if self.failed:
            return self._fail("the vehicle FMU stopped after an earlier error; instantiate it again")
        if not (math.isfinite(step_size) and step_size > 0):
            return self._fail(f"communication step {step_size!r} s: must be a positive number of seconds")
        rail = self._rail()
        if not all(map(math.isfinite, rail.tolist())):
            return self._fail(f"t = {current_time:.6g} s: rail_free_displacement inputs {rail.tolist()}: "
                              "must be finite numbers of metres")
        try:
            return self._step(current_time, step_size, rail)
        except Exception as error:
            return self._fail(f"t = {current_time:.6g} s: {type(error).__name__}: {error}")

    def _step(self, current_time, step_size, rail) -> bool:
        if self.values["input_delay"]:
            # Under a Jacobi master the track has not yet taken the force this vehicle gave
            # at the last step; it adds its two-step response to the free displacement.
            rail = rail + self.values["track_compliance_2"] * self.wheel["force"]
        d = self.dynamics
        if abs(step_size - d.dt) > 1e-12 * step_size:
            # Newmark's effective matrices belong to one step size: carry the state over.
            new = self._dynamics(step_size, current_time)
            if d.steps == 0:
                new.equilibrate(self.start_rail)
            else:
                new.set_state(d.q, d.qd, d.rail_displacement)
            self.dynamics = new
            self._bind()
        self.dynamics.step(rail)
        self._outputs()
        return True
