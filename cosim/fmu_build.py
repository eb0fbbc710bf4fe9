"""Building the FMUs: pythonfmu packaging, then the modelDescription pythonfmu 0.7 leaves
incomplete is finished here (units, InitialUnknowns, the real output dependencies).

Every FMU gets a model identifier of its own, derived from a hash of what went into it:
all pythonfmu FMUs of a process share one Python interpreter, so the module names inside
two different FMUs must differ.
"""
import hashlib
import io
import json
import shutil
import tempfile
import zipfile
from dataclasses import asdict, dataclass
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np

from fmu_track import convolution, fmu_slave
from fmu_track.defects import baseline, build_defect_kernel, defect_supports
from fmu_track.fmu_interface import Sensors, track_variables
from fmu_track.kernel import DEFAULT_REACH, Kernel, build_kernel, default_reach
from fmu_track.site import Site
from vehicle_models.fmu_interface import ENGINE_MODULES as VEHICLE_ENGINE
from vehicle_models.fmu_interface import vehicle_variables
from vehicle_models.irregularity import Irregularity
from vehicle_models.vehicle import Vehicle

from .studies import write_atomically

CACHE = Path("build/cache")
UNIT_NAMES = {"m": {"m": 1}, "m/s": {"m": 1, "s": -1}, "m/s2": {"m": 1, "s": -2}, "N": {"kg": 1, "m": 1, "s": -2},
              "s": {"s": 1}, "m/N": {"kg": -1, "s": 2}, "rad": {"rad": 1}, "rad/s2": {"rad": 1, "s": -2},
              "kg": {"kg": 1}, "1": {}, "N/m1.5": None}  # no BaseUnit: FMI exponents are whole numbers


@dataclass(frozen=True)
class TrackBuild:
    path: Path
    model_identifier: str
    kernel: Kernel
    seconds_kernel: float


def _digest(*parts) -> str:
    return hashlib.sha256(repr(parts).encode()).hexdigest()[:12]


def track_kernel(site: Site, step: float, supports: bool, cache: Path = CACHE,
                 reach: float | None = None) -> tuple[Kernel, bool]:
    """The site's kernels for the step, out to `reach` m each side (default_reach of the
    site's track if not given), from the cache under
    build/cache when it holds them for exactly these inputs (the key hashes the whole
    track and every setting).  A site with defects gets the kernels of its periodic
    baseline (the defects enter as fixed sources, :func:`defect_kernel`)."""
    track = baseline(site.track())
    reach = default_reach(track) if reach is None else reach
    # v2: kernels carry ground that couples the supports, and judge the tail after the load.
    # v4, the support tables only: the coupled chain's ratio, and the nearest support's
    # entries off the supports (the rail's tables are as in v3).  v5: support tables built
    # in groups of source positions (soil kernels at 1e-4 s) took one group's receivers.
    version = "kernel-v5" if supports else "kernel-v3"
    key = _digest(version, track, step, supports, *(() if reach == DEFAULT_REACH else (reach,)))
    path = Path(cache) / f"kernel-{key}.npz"
    if path.exists():
        try:
            return Kernel.load(path), True
        except Exception:  # a damaged cache is rebuilt, never trusted
            path.unlink(missing_ok=True)
    kernel = build_kernel(track, step, supports=supports, reach=reach)
    write_atomically(path, lambda tmp: Path(tmp).write_bytes(_saved(kernel)))
    return kernel, False


def defect_kernel(site: Site, kernel: Kernel, sensors: Sensors) -> Kernel | None:
    """The fixed-force kernels of the site's defects (None without any) for its periodic
    kernel, with their own sleepers' tables when the FMU has sleeper sensors."""
    track = site.track()
    if defect_supports(track).size == 0:
        return None
    return build_defect_kernel(track, kernel, supports=bool(sensors.sleepers))


def _saved(kernel: Kernel) -> bytes:
    buffer = io.BytesIO()
    kernel.save(buffer)
    return buffer.getvalue()


def _finish_model_description(xml: bytes, variables: list[dict]) -> bytes:
    """Add units, InitialUnknowns and the dependencies: no output depends directly on an
    input (outputs are computed inside doStep from the inputs held over it)."""
    root = ET.fromstring(xml)
    units = sorted({v["unit"] for v in variables})
    unit_node = ET.Element("UnitDefinitions")
    for unit in units:
        u = ET.SubElement(unit_node, "Unit", name=unit)
        if UNIT_NAMES[unit] is not None:
            ET.SubElement(u, "BaseUnit", {k: str(e) for k, e in UNIT_NAMES[unit].items()})
    children = list(root)
    at = next(i for i, c in enumerate(children) if c.tag not in ("ModelExchange", "CoSimulation"))
    root.insert(at, unit_node)
    by_name = {v["name"]: v for v in variables}
    model_variables = root.find("ModelVariables")
    index = {}
    for i, sv in enumerate(model_variables, 1):
        spec = by_name[sv.get("name")]
        index[sv.get("name")] = i
        real = sv.find("Real")
        real.set("unit", spec["unit"])
        if spec["causality"] == "output" and spec["variability"] != "constant":
            sv.set("initial", "calculated")
            real.attrib.pop("start", None)
    structure = root.find("ModelStructure")
    for child in list(structure):
        structure.remove(child)
    outputs = ET.SubElement(structure, "Outputs")
    initial = ET.SubElement(structure, "InitialUnknowns")
    for v in variables:
        if v["causality"] == "output":
            ET.SubElement(outputs, "Unknown", index=str(index[v["name"]]), dependencies="")
            if v["variability"] != "constant":
                ET.SubElement(initial, "Unknown", index=str(index[v["name"]]), dependencies="")
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def package_fmu(template: Path, template_class: str, model_identifier: str, files: dict,
                variables: list[dict], out: Path) -> Path:
    """Build an FMU from a slave template: the class is renamed to the model identifier
    (pythonfmu finds it by its `class Name(Fmi2Slave):` line), `files` (resource name ->
    bytes) go into resources, and the finished FMU replaces `out` in one move."""
    from pythonfmu import FmuBuilder

    out = Path(out)
    source = Path(template).read_text()
    line = f"class {template_class}(Fmi2Slave):"
    if line not in source:
        raise RuntimeError(f"{template}: no line {line!r} to rename")
    with tempfile.TemporaryDirectory(prefix="trackfmu-build-") as tmp:
        tmp = Path(tmp)
        src = tmp / "src"
        src.mkdir()
        script = src / f"{model_identifier}.py"
        script.write_text(source.replace(line, f"class {model_identifier}(Fmi2Slave):"))
        for name, data in files.items():
            (src / name).parent.mkdir(parents=True, exist_ok=True)
            (src / name).write_bytes(data)
        extra = [p for p in src.iterdir() if p != script]
        built = FmuBuilder.build_FMU(script, dest=tmp / f"{model_identifier}.fmu", project_files=extra,
                                     canHandleVariableCommunicationStepSize=False,
                                     canGetAndSetFMUstate=False, canSerializeFMUstate=False)
        finished = tmp / "finished.fmu"
        with zipfile.ZipFile(built) as zin, zipfile.ZipFile(finished, "w", zipfile.ZIP_DEFLATED) as zout:
            for item in zin.infolist():
                data = zin.read(item.filename)
                if item.filename == "modelDescription.xml":
                    data = _finish_model_description(data, variables)
                zout.writestr(item, data)
        write_atomically(out, lambda t: shutil.copyfile(finished, t))
    return out


def build_track_fmu(site: Site, wheels: int, out: Path, step: float = 1e-4, sensors: Sensors | None = None,
                    track_start: float = -50.0, track_end: float = 5000.0, reach: float | None = None,
                    top_speed: float = convolution.MULTIRATE_TOP_SPEED) -> TrackBuild:
    """The track FMU for `wheels` wheels on one rail of the site, kernels for `step` out to
    `reach` m each side (default: 20 m, 30 m where the ground couples the supports; soft
    ground near its critical speed needs more, docs/site-format.md), its multirate sum set
    up for wheels up to `top_speed` m/s (a faster one is warned of, once, and its error
    bound grows as the square of its speed)."""
    import time

    sensors = sensors or Sensors()
    reach = default_reach(baseline(site.track())) if reach is None else reach

    if not (isinstance(wheels, int) and 1 <= wheels <= 256):
        raise ValueError(f"wheels = {wheels!r}: must be a whole number from 1 to 256")
    if not (isinstance(reach, (int, float)) and np.isfinite(reach) and reach > 0):
        raise ValueError(f"reach = {reach!r} m: must be a distance > 0")
    if not (isinstance(top_speed, (int, float)) and np.isfinite(top_speed) and top_speed > 0):
        raise ValueError(f"top_speed = {top_speed!r} m/s: must be a speed > 0")
    if not track_start < track_end:
        raise ValueError(f"track_start = {track_start!r} m must lie before track_end = {track_end!r} m")
    start = time.perf_counter()
    kernel, _ = track_kernel(site, step, supports=bool(sensors.sleepers), reach=reach)
    defects = defect_kernel(site, kernel, sensors)
    overridden = defect_supports(site.track())
    seconds = time.perf_counter() - start
    variables = track_variables(wheels, sensors, kernel.instantaneous_compliance, step, track_start, track_end,
                                kernel.compliance_at_lag(2))
    model_id = "Track_" + _digest(site.name, repr(site.track()), step, wheels, sensors, track_start, track_end,
                                  *(() if reach == DEFAULT_REACH else (reach,)),
                                  *(() if top_speed == convolution.MULTIRATE_TOP_SPEED else (float(top_speed),)))
    config = {
        "description": f"Track and subgrade of {site.name}: {site.description}. One rail, {wheels} wheels, "
                       f"kernels for a {step:g} s step (memory {kernel.memory:.3f} s)."
                       + ("" if defects is None else f" Overridden supports {overridden.tolist()} "
                          "enter as fixed sources."),
        "wheels": wheels, "rail_points": list(sensors.rail_points), "sleepers": list(sensors.sleepers),
        "track_start": track_start, "track_end": track_end, "variables": variables,
        "multirate": convolution.multirate_plan(kernel, top_speed=top_speed),
        "defects": (overridden * kernel.spacing).tolist(),
    }
    if defects is not None:
        config["defects_multirate"] = convolution.defect_plan(defects, top_speed)
    files = {
        f"{model_id}_config.json": json.dumps(config, indent=1).encode(),
        f"{model_id}_kernel.npz": _saved(kernel),
        f"{model_id}_convolution.py": Path(convolution.__file__).read_bytes(),
    }
    if defects is not None:
        files[f"{model_id}_defects.npz"] = _saved(defects)
    path = package_fmu(Path(fmu_slave.__file__), "TrackFmu", model_id, files, variables, out)
    return TrackBuild(path, model_id, kernel, seconds)


def build_vehicle_fmu(vehicle: Vehicle, out: Path, irregularity: Irregularity | None = None) -> Path:
    """The vehicle FMU: the 10-DOF vehicle with Hertz contact and, optionally, a rail
    irregularity profile carried inside it."""
    import vehicle_models
    from vehicle_models import fmu_slave as vehicle_slave

    label = irregularity.source if irregularity is not None else "none"
    variables = vehicle_variables(vehicle.name, label)
    profile = None
    if irregularity is not None:
        profile = {"x": irregularity.x.tolist(), "r": irregularity.r.tolist(), "source": irregularity.source}
    model_id = "Vehicle_" + _digest(asdict(vehicle), profile)
    config = {
        "description": f"{vehicle.name}: {vehicle.description}. 10-DOF vertical vehicle with Hertz wheel-rail "
                       f"contact; forces per wheel on one rail. Rail irregularity: {label}.",
        "vehicle": asdict(vehicle), "irregularity": profile, "variables": variables,
        "engine_modules": list(VEHICLE_ENGINE),
    }
    package = Path(vehicle_models.__file__).parent
    files = {f"{model_id}_config.json": json.dumps(config).encode(),
             f"{model_id}_engine/__init__.py": f"from . import {', '.join(VEHICLE_ENGINE)}\n".encode()}
    for module in VEHICLE_ENGINE:
        files[f"{model_id}_engine/{module}.py"] = (package / f"{module}.py").read_bytes()
    return package_fmu(Path(vehicle_slave.__file__), "VehicleFmu", model_id, files, variables, out)
