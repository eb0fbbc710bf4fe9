"""The track FMU's variables: names, causality, units and descriptions (DESIGN section 4).

One list drives both the FMU (which registers exactly these) and the build step (which
writes their units and dependencies into the modelDescription), so the two cannot drift.

Timing, as a vehicle engineer needs it: the forces set before a doStep from t to t + h
are held over that step at the positions set with them.  After the step the outputs are
the rail motion at t + h under each wheel (at the positions set), and the free
displacement: the rail displacement at t + 2h that the forces so far will cause, before
the next step's force adds `instantaneous_compliance` times itself, under the place each
wheel will have at t + 2h (extrapolated from its last three positions, exact at constant
acceleration).  No output depends on an input of the same communication point (no
direct feedthrough).  Under a Jacobi master (`input_delay = 1`) every force arrives one
step late; see the parameter's description.
"""
from dataclasses import dataclass


@dataclass(frozen=True)
class Sensors:
    """Fixed sensors: rail points (m along the track) and sleepers (support index)."""

    rail_points: tuple[float, ...] = ()
    sleepers: tuple[int, ...] = ()


def variable(name, causality, unit, description, variability="continuous", start=None):
    return {"name": name, "causality": causality, "variability": variability, "unit": unit,
            "description": description, "start": start}


def track_variables(n_wheels: int, sensors: Sensors, compliance: float, step: float,
                    track_start: float, track_end: float, compliance_2: float = 0.0) -> list[dict]:
    """Every variable of a track FMU with `n_wheels` wheels and these sensors."""
    out = [
        variable("step_size", "output", "s", "communication step the kernels were built for; "
                 "every doStep must use it", "constant", step),
        variable("instantaneous_compliance", "output", "m/N",
                 "rail displacement at the end of a step per newton held over that step under "
                 "the same wheel: hand it to the vehicle to solve the contact implicitly",
                 "constant", compliance),
        variable("two_step_compliance", "output", "m/N",
                 "rail displacement one step later still, per newton held over one step, under the "
                 "same wheel (what a vehicle under a Jacobi master adds for its previous force)",
                 "constant", compliance_2),
        variable("input_delay", "parameter", "1",
                 "0 under a Gauss-Seidel master (the vehicle steps first); 1 under a Jacobi master, "
                 "where the forces set before a step are those of the step before: they are held "
                 "over that earlier step, the rail outputs are at the start of the step and the free "
                 "displacement leaves out the last two forces", "fixed", 0.0),
        variable("track_start", "output", "m", "first position of the modelled track", "constant", track_start),
        variable("track_end", "output", "m", "last position of the modelled track", "constant", track_end),
        variable("preload_speed", "parameter", "m/s",
                 "speed of the static wheel loads the track carries before t = 0 (0: at rest)",
                 "fixed", 0.0),
    ]
    for i in range(1, n_wheels + 1):
        w = f"wheel[{i}]"
        out += [
            variable(f"{w}.force", "input", "N",
                     f"vertical force of wheel {i} on the rail, downward positive, held over the coming step", start=0.0),
            variable(f"{w}.position", "input", "m",
                     f"position of wheel {i} along the track, held over the coming step", start=0.0),
            variable(f"{w}.preload_force", "parameter", "N",
                     f"static load of wheel {i} carried before t = 0, downward positive", "fixed", 0.0),
            variable(f"{w}.rail_displacement", "output", "m",
                     f"rail displacement under wheel {i}, downward positive"),
            variable(f"{w}.rail_velocity", "output", "m/s",
                     f"rail velocity under wheel {i}, downward positive"),
            variable(f"{w}.rail_free_displacement", "output", "m",
                     f"rail displacement one step ahead from the forces so far, before the next step's "
                     f"force, where wheel {i} will then be (extrapolated from its last positions)"),
        ]
    for k, x in enumerate(sensors.rail_points, 1):
        out.append(variable(f"rail[{k}].displacement", "output", "m",
                            f"rail displacement at x = {x:g} m, downward positive"))
    for k, m in enumerate(sensors.sleepers, 1):
        s = f"sleeper[{k}]"
        out += [
            variable(f"{s}.displacement", "output", "m", f"displacement of sleeper {m} (x = {m} spacings), downward positive"),
            variable(f"{s}.acceleration", "output", "m/s2", f"acceleration of sleeper {m}, downward positive"),
            variable(f"{s}.subgrade_force", "output", "N",
                     f"force of the ballast on the subgrade under sleeper {m} (one rail seat), downward positive"),
        ]
    return out
