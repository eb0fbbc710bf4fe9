"""The vehicle FMU's variables (DESIGN section 4): one list for the FMU and its build.

Timing: before a doStep from t to t + h the vehicle takes, per wheel, the rail
displacement the track will have at t + h from its earlier forces (the track FMU's
`rail_free_displacement`).  It solves its contact with the track's instantaneous
compliance (parameter `track_compliance`) and, after the step, gives the force to hold on
the rail over that step and the wheel positions at t + h.  No output depends on an input
of the same communication point.  Forces are per wheel on the modelled rail: half the
wheelset's load (both rails carry the same).  Under a Jacobi master (`input_delay = 1`,
with the track FMU's `input_delay = 1`) the free displacement comes without the vehicle's
last force, and the vehicle adds `track_compliance_2` times it.
"""

# The modules of vehicle_models the vehicle FMU carries as its engine.
ENGINE_MODULES = ("vehicle", "contact", "compiled", "irregularity", "dynamics")


def variable(name, causality, unit, description, variability="continuous", start=None):
    return {"name": name, "causality": causality, "variability": variability, "unit": unit,
            "description": description, "start": start}


def vehicle_variables(vehicle_name: str, irregularity: str) -> list[dict]:
    out = [
        variable("x0", "parameter", "m", "position of the car-body centre at t = 0", "fixed", 0.0),
        variable("speed", "parameter", "m/s", "running speed at t = 0", "fixed", 0.0),
        variable("acceleration", "parameter", "m/s2", "constant longitudinal acceleration", "fixed", 0.0),
        variable("track_compliance", "parameter", "m/N",
                 "the track's instantaneous compliance (rail displacement at the end of a step per "
                 "newton held over it); 0 for a rigid rail", "fixed", 0.0),
        variable("track_compliance_2", "parameter", "m/N",
                 "under a Jacobi master: the track's two-step compliance (its output "
                 "two_step_compliance), the displacement a force still adds one step after its own", "fixed", 0.0),
        variable("input_delay", "parameter", "1",
                 "0 under a Gauss-Seidel master (the vehicle steps first); 1 under a Jacobi master, "
                 "where the track takes each force one step late and its free displacement leaves out "
                 "this vehicle's last force, which the vehicle then adds", "fixed", 0.0),
        variable("contact_coefficient", "parameter", "N/m1.5",
                 "Hertz coefficient C_H of each wheel-rail contact, F = C_H delta^1.5", "fixed", 9.4e10),
        variable("irregularity_scale", "parameter", "1",
                 f"factor on the built-in rail irregularity ({irregularity}); 0 for a smooth rail", "fixed", 1.0),
        variable("roughness_amplitude", "parameter", "m",
                 "amplitude of an added harmonic roughness, positive = dip at x = 0", "fixed", 0.0),
        variable("roughness_wavelength", "parameter", "m", "wavelength of the harmonic roughness", "fixed", 1.0),
        variable("car_body.displacement", "output", "m", f"car-body bounce of the {vehicle_name}, downward positive"),
        variable("car_body.acceleration", "output", "m/s2", "car-body bounce acceleration, downward positive"),
        variable("car_body.pitch_acceleration", "output", "rad/s2", "car-body pitch acceleration, front down positive"),
        variable("bogie[1].acceleration", "output", "m/s2", "front bogie bounce acceleration, downward positive"),
        variable("bogie[2].acceleration", "output", "m/s2", "rear bogie bounce acceleration, downward positive"),
    ]
    for i in range(1, 5):
        w = f"wheel[{i}]"
        out += [
            variable(f"{w}.rail_free_displacement", "input", "m",
                     f"rail displacement under wheel {i} at the end of the coming step from the track's "
                     "earlier forces, downward positive", start=0.0),
            variable(f"{w}.force", "output", "N",
                     f"force of wheel {i} on the modelled rail held over the last step, downward positive"),
            variable(f"{w}.position", "output", "m", f"position of wheel {i} along the track (wheel 1 leads)"),
            variable(f"{w}.contact_force", "output", "N", f"Hertz contact force of wheel {i} now, compression positive"),
            variable(f"{w}.static_force", "output", "N",
                     f"static load of wheel {i} on the modelled rail (half its wheelset's share of the weight)"),
            variable(f"{w}.displacement", "output", "m", f"wheelset {i} bounce, downward positive"),
            variable(f"{w}.irregularity", "output", "m", f"rail irregularity under wheel {i}, positive = dip"),
        ]
    return out
