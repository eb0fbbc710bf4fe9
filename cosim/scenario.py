"""Scenario files (docs/scenario-format.md): which FMUs, their parameters, the connections,
the communication step, the duration and what to record.  A scenario parses into plain
dataclasses before any FMU is loaded, so a bad file fails first, with a message naming
the file, the key, the value and what is allowed.
"""
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

ALGORITHMS = ("gauss-seidel", "jacobi")
TOP = {"name", "description", "step", "duration", "algorithm", "order", "fmu", "connection", "rail_input", "record",
       "summary", "output"}


class ScenarioError(ValueError):
    """A scenario that cannot be run, with the reason."""


@dataclass(frozen=True)
class Connection:
    """`source` (fmu.variable, an output) feeds `target` (fmu.variable, an input or a
    parameter), multiplied by `scale` (for a partner that works in other units or signs)."""

    source: tuple[str, str]
    target: tuple[str, str]
    scale: float = 1.0


@dataclass(frozen=True)
class RailInput:
    """The rail displacement for a vehicle FMU that brings its own wheel-rail contact:
    before each step `target` gets scale * (free + compliance * forecast), with `free` the
    track's free displacement under the wheel at the end of the coming step, `compliance`
    the track's instantaneous compliance and forecast = 2 F_n-1 - F_n-2 the vehicle's force
    `force` (times force_scale, so in the track's convention: N, downward on the rail) for
    the coming step, extrapolated from its last two."""

    free: tuple[str, str]
    compliance: tuple[str, str]
    force: tuple[str, str]
    target: tuple[str, str]
    scale: float = 1.0
    force_scale: float = 1.0


@dataclass(frozen=True)
class FmuEntry:
    name: str
    path: Path
    parameters: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    source: str
    step: float
    duration: float
    algorithm: str
    order: tuple[str, ...]
    fmus: tuple[FmuEntry, ...]
    connections: tuple[Connection, ...]
    record: tuple[tuple[str, str], ...]
    contact_forces: tuple[tuple[str, str], ...]
    rail_deflections: tuple[tuple[str, str], ...]
    output: Path
    rail_inputs: tuple[RailInput, ...] = ()

    @property
    def steps(self) -> int:
        return int(round(self.duration / self.step))


def _fail(source, key, value, allowed):
    raise ScenarioError(f"{source}: key '{key}' = {value!r}: {allowed}")


def _number(source, table, key, where, positive=True):
    if key not in table:
        raise ScenarioError(f"{source}: missing key '{where}{key}'")
    v = table[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or (positive and v <= 0):
        _fail(source, where + key, v, "must be a number > 0" if positive else "must be a finite number")
    return float(v)


def _reference(source, text, key, fmus) -> tuple[str, str]:
    if not isinstance(text, str) or "." not in text:
        _fail(source, key, text, "must be 'fmu.variable', for example 'track.wheel[1].force'")
    fmu, variable = text.split(".", 1)
    if fmu not in fmus:
        _fail(source, key, text, f"names no FMU of this scenario; FMUs: {', '.join(sorted(fmus))}")
    return fmu, variable


def parse_scenario(data: dict, source: str, base: Path = Path(".")) -> Scenario:
    unknown = sorted(set(data) - TOP)
    if unknown:
        _fail(source, unknown[0], data[unknown[0]], f"unknown key; allowed: {', '.join(sorted(TOP))}")
    name = data.get("name", Path(source).stem)
    step = _number(source, data, "step", "")
    duration = _number(source, data, "duration", "")
    if duration < step:
        _fail(source, "duration", duration, f"must be at least one step ({step} s)")
    if abs(duration / step - round(duration / step)) > 1e-6:
        _fail(source, "duration", duration, f"must be a whole number of steps of {step} s")
    algorithm = data.get("algorithm", "gauss-seidel")
    if algorithm not in ALGORITHMS:
        _fail(source, "algorithm", algorithm, f"must be one of {', '.join(ALGORITHMS)}")
    table = data.get("fmu")
    if not isinstance(table, dict) or not table:
        raise ScenarioError(f"{source}: needs at least one [fmu.NAME] table with a 'path'")
    fmus = []
    for fmu_name, entry in table.items():
        where = f"fmu.{fmu_name}."
        if not isinstance(entry, dict) or "path" not in entry:
            raise ScenarioError(f"{source}: missing key '{where}path' (the FMU file)")
        extra = sorted(set(entry) - {"path", "parameters"})
        if extra:
            _fail(source, where + extra[0], entry[extra[0]], "unknown key; allowed: path, parameters")
        params = entry.get("parameters", {})
        if not isinstance(params, dict):
            _fail(source, where + "parameters", params, "must be a table of variable = value")
        for key, value in params.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                _fail(source, f"{where}parameters.{key}", value, "must be a finite number")
        path = Path(entry["path"])
        fmus.append(FmuEntry(fmu_name, path if path.is_absolute() else base / path, dict(params)))
    names = {f.name for f in fmus}
    order = data.get("order", [f.name for f in fmus])
    if not isinstance(order, list) or sorted(order) != sorted(names):
        _fail(source, "order", order, f"must list every FMU once: {', '.join(sorted(names))}")
    connections = []
    for i, c in enumerate(data.get("connection", [])):
        where = f"connection[{i + 1}]."
        if not isinstance(c, dict) or "from" not in c or "to" not in c:
            raise ScenarioError(f"{source}: {where[:-1]} needs 'from' and 'to'")
        extra = sorted(set(c) - {"from", "to", "scale"})
        if extra:
            _fail(source, where + extra[0], c[extra[0]], "unknown key; allowed: from, to, scale")
        scale = _number(source, c, "scale", where, positive=False) if "scale" in c else 1.0
        connections.append(Connection(_reference(source, c["from"], where + "from", names),
                                      _reference(source, c["to"], where + "to", names), scale))
    rail_inputs = []
    for i, r in enumerate(data.get("rail_input", [])):
        where = f"rail_input[{i + 1}]."
        keys = ("from", "compliance", "force", "to")
        if not isinstance(r, dict) or any(k not in r for k in keys):
            raise ScenarioError(f"{source}: {where[:-1]} needs 'from', 'compliance', 'force' and 'to'")
        extra = sorted(set(r) - set(keys) - {"scale", "force_scale"})
        if extra:
            _fail(source, where + extra[0], r[extra[0]],
                  "unknown key; allowed: from, compliance, force, to, scale, force_scale")
        scale, force_scale = (_number(source, r, k, where, positive=False) if k in r else 1.0
                              for k in ("scale", "force_scale"))
        free, compliance, force, target = (_reference(source, r[k], where + k, names) for k in keys)
        if algorithm != "gauss-seidel":
            _fail(source, where + "to", r["to"], "a rail input forecasts the force of the step: gauss-seidel only")
        if compliance[0] != free[0] or force[0] != target[0] or order.index(target[0]) > order.index(free[0]):
            _fail(source, where + "to", r["to"], "'from' and 'compliance' must name the track FMU, 'force' and 'to' "
                  "the vehicle FMU, and the vehicle must step before the track (order)")
        rail_inputs.append(RailInput(free, compliance, force, target, scale, force_scale))
    targets = [c.target for c in connections] + [r.target for r in rail_inputs]
    for t in targets:
        if targets.count(t) > 1:
            _fail(source, "connection", ".".join(t), "is the target of more than one connection or rail input")

    def refs(table, key, where):
        values = table.get(key, [])
        if not isinstance(values, list):
            _fail(source, where + key, values, "must be a list of 'fmu.variable' names")
        return tuple(_reference(source, v, f"{where}{key}", names) for v in values)

    record = data.get("record", {})
    summary = data.get("summary", {})
    output = data.get("output", {}).get("dir", f"build/{name}")
    return Scenario(name, data.get("description", ""), source, step, duration, algorithm, tuple(order),
                    tuple(fmus), tuple(connections), refs(record, "variables", "record."),
                    refs(summary, "contact_forces", "summary."), refs(summary, "rail_deflections", "summary."),
                    Path(output), tuple(rail_inputs))


def load_scenario(path) -> Scenario:
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such scenario file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML ({exc})") from None
    return parse_scenario(data, str(path), path.parent)
