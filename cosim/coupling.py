"""A vehicle FMU coupled to a track FMU: the scenario that connects them, written as a
scenario file (docs/scenario-format.md) so that what the demo runs, a user can run and
edit with `trackfmu run`."""
from pathlib import Path

from .studies import write_atomically


def vehicle_on_track(name: str, track_fmu: Path, vehicle_fmu: Path, output: Path, speed: float, x0: float,
                     duration: float, step: float = 1e-4, algorithm: str = "gauss-seidel",
                     record_extra: tuple[str, ...] = (), rail_input: bool = False) -> str:
    """Scenario text for our 10-DOF vehicle FMU on our track FMU (4 wheels).  Gauss-Seidel,
    the vehicle stepping first: its forces of a step reach the track in the same step, and
    it solves the contact with the track's instantaneous compliance (DESIGN section 4).
    Jacobi: both FMUs are told that every force reaches the track one step late
    (`input_delay`), and the vehicle also takes the track's two-step compliance.
    rail_input: the vehicle is coupled as a vehicle FMU from elsewhere would be, one that
    brings its own contact and knows nothing of the track: it gets no compliance, and the
    master hands it the rail displacement with its forecast force in ([[rail_input]])."""
    jacobi = algorithm == "jacobi"
    if rail_input and jacobi:
        raise ValueError("a rail input forecasts the force of the step: gauss-seidel only")
    lines = [
        f'name = "{name}"',
        f'description = "10-DOF vehicle at {speed:g} m/s coupled to the track FMU"',
        f"step = {step!r}",
        f"duration = {duration!r}",
        f'algorithm = "{algorithm}"',
        'order = ["vehicle", "track"]',
        "",
        "[fmu.track]",
        f'path = "{Path(track_fmu).resolve()}"',
        "[fmu.track.parameters]",
        f"preload_speed = {speed!r}",
    ] + (["input_delay = 1.0"] if jacobi else []) + [
        "",
        "[fmu.vehicle]",
        f'path = "{Path(vehicle_fmu).resolve()}"',
        "[fmu.vehicle.parameters]",
        f"speed = {speed!r}",
        f"x0 = {x0!r}",
    ] + (["input_delay = 1.0"] if jacobi else [])
    if not rail_input:
        lines += ["", "[[connection]]", 'from = "track.instantaneous_compliance"', 'to = "vehicle.track_compliance"']
    if jacobi:
        lines += ["", "[[connection]]", 'from = "track.two_step_compliance"', 'to = "vehicle.track_compliance_2"']
    for i in range(1, 5):
        w = f"wheel[{i}]"
        links = [(f"vehicle.{w}.force", f"track.{w}.force"), (f"vehicle.{w}.position", f"track.{w}.position"),
                 (f"vehicle.{w}.static_force", f"track.{w}.preload_force")]
        if not rail_input:
            links.append((f"track.{w}.rail_free_displacement", f"vehicle.{w}.rail_free_displacement"))
        for src, dst in links:
            lines += ["", "[[connection]]", f'from = "{src}"', f'to = "{dst}"']
        if rail_input:
            lines += ["", "[[rail_input]]", f'from = "track.{w}.rail_free_displacement"',
                      'compliance = "track.instantaneous_compliance"', f'force = "vehicle.{w}.force"',
                      f'to = "vehicle.{w}.rail_free_displacement"']
    forces = [f'"vehicle.wheel[{i}].contact_force"' for i in range(1, 5)]
    rails = [f'"track.wheel[{i}].rail_displacement"' for i in range(1, 5)]
    extra = [f'"{r}"' for r in ("vehicle.car_body.acceleration", "vehicle.wheel[1].irregularity") + record_extra]
    lines += [
        "",
        "[record]",
        f"variables = [{', '.join(extra)}]",
        "",
        "[summary]",
        f"contact_forces = [{', '.join(forces)}]",
        f"rail_deflections = [{', '.join(rails)}]",
        "",
        "[output]",
        f'dir = "{Path(output).resolve()}"',
    ]
    return "\n".join(lines) + "\n"


def write_scenario(path: Path, text: str) -> Path:
    write_atomically(path, lambda tmp: tmp.write_text(text))
    return Path(path)
