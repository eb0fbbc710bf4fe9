"""Site files: the track and its supports, described in TOML (docs/site-format.md).

A site loads into an immutable :class:`Site`, or fails with :class:`SiteError` naming the
file, the key, the value found and what is allowed; nothing half-loaded is returned.
"""
import math
import tomllib
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path

from .fem25d.material import Soil
from .fem25d.mesh import Block, Layer, MeshSpec
from .fem25d.subgrade import Fem25dSubgrade
from .rail import Rail
from .support import LysmerSubgrade, RigidSubgrade, SpringSubgrade, SupportChain
from .track import Track


class SiteError(ValueError):
    """A site file that cannot be used, with the reason."""


@dataclass(frozen=True)
class Rule:
    """One key of a site file: its meaning, unit and allowed values."""

    unit: str
    check: str  # "positive", "non-negative", "real", "poisson", "integer", "text"
    required: bool = True

    def allowed(self) -> str:
        return {
            "positive": "a number > 0",
            "non-negative": "a number >= 0",
            "real": "a finite number",
            "poisson": "a number in (-1, 0.5)",
            "integer": "an integer",
            "text": "a string",
        }[self.check]

    def accepts(self, value) -> bool:
        if self.check == "text":
            return isinstance(value, str)
        if self.check == "integer":
            return isinstance(value, int) and not isinstance(value, bool)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            return False
        return {
            "positive": value > 0,
            "non-negative": value >= 0,
            "real": True,
            "poisson": -1 < value < 0.5,
        }[self.check]


RAIL = {
    "youngs_modulus": Rule("Pa", "positive"),
    "second_moment": Rule("m^4", "positive"),
    "mass_per_length": Rule("kg/m", "positive"),
    "axial_force": Rule("N", "real", required=False),
    "temperature_change": Rule("K", "real", required=False),
    "area": Rule("m^2", "positive", required=False),
    "expansion_coefficient": Rule("1/K", "positive", required=False),
    "loss_factor": Rule("-", "non-negative", required=False),
}
PAD = {"stiffness": Rule("N/m", "positive"), "damping": Rule("N s/m", "non-negative")}
SLEEPER = {
    "mass": Rule("kg", "positive"),
    "spacing": Rule("m", "positive"),
    "footprint_length": Rule("m", "positive"),
    "footprint_width": Rule("m", "positive"),
}
BALLAST = {
    "stiffness": Rule("N/m", "positive"),
    "damping": Rule("N s/m", "non-negative"),
    "mass": Rule("kg", "positive"),
}
SUBGRADE = {
    "rigid": {},
    "spring": {"stiffness": Rule("N/m", "positive"), "damping": Rule("N s/m", "non-negative")},
    "lysmer": {
        "youngs_modulus": Rule("Pa", "positive"),
        "poisson_ratio": Rule("-", "poisson"),
        "density": Rule("kg/m^3", "positive"),
    },
}
FEM25D = {
    "level": Rule("-", "text", required=False),
    "damping_law": Rule("-", "text", required=False),
    "half_width": Rule("m", "positive", required=False),
    "depth": Rule("m", "positive", required=False),
    "max_frequency": Rule("Hz", "positive", required=False),
    "elements_per_wavelength": Rule("-", "positive", required=False),
    "absorbing_thickness": Rule("m", "positive", required=False),
    "max_wavenumber": Rule("rad/m", "positive", required=False),
    "interface_length": Rule("m", "positive", required=False),
    "interface_width": Rule("m", "positive", required=False),
}
SOIL = {
    "name": Rule("-", "text", required=False),
    "youngs_modulus": Rule("Pa", "positive"),
    "poisson_ratio": Rule("-", "poisson"),
    "density": Rule("kg/m^3", "positive"),
    "damping_ratio": Rule("-", "non-negative"),
}
# What an override may change: everything of a support except the spacing and footprint.
OVERRIDABLE = {"pad": PAD, "sleeper": {"mass": SLEEPER["mass"]}, "ballast": BALLAST}
TOP = {"name", "description", "rail", "pad", "sleeper", "ballast", "subgrade", "override"}


@dataclass(frozen=True)
class Override:
    """Supports first..last (inclusive) carry a changed chain; `note` says why."""

    first: int
    last: int
    chain: SupportChain
    note: str


@dataclass(frozen=True)
class Site:
    """A loaded, validated site."""

    name: str
    description: str
    source: str
    rail: Rail
    spacing: float
    footprint_length: float
    footprint_width: float
    support: SupportChain
    overrides: tuple[Override, ...]

    def track(self, speed: float = 0.0) -> Track:
        """The track as a train at `speed` (m/s) meets it: only a 2.5D subgrade at the
        dissertation's level depends on the speed (at rest it is the local level)."""
        ground = self.support.subgrade
        moving = ground.at_speed(speed) if hasattr(ground, "at_speed") else ground

        def at_speed(chain: SupportChain) -> SupportChain:
            # Overrides keep the site's ground (a 2.5D section is one continuum).
            return chain if moving is ground or chain.subgrade is not ground else replace(chain, subgrade=moving)

        per_support = {}
        for ov in self.overrides:
            chain = at_speed(ov.chain)
            for m in range(ov.first, ov.last + 1):
                per_support[m] = chain
        return Track(self.rail, self.spacing, at_speed(self.support), per_support)


class _Reader:
    """Checks tables against rules, naming the file and dotted key in every error."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, key: str, value, allowed: str):
        raise SiteError(f"{self.source}: key '{key}' = {value!r}: {allowed}")

    def table(self, data: dict, key: str) -> dict:
        if key not in data:
            raise SiteError(f"{self.source}: missing table [{key}]")
        value = data[key]
        if not isinstance(value, dict):
            self.fail(key, value, "must be a table")
        return value

    def values(self, table: dict, rules: dict, prefix: str, partial: bool = False) -> dict:
        for key in table:
            if key not in rules:
                allowed = ", ".join(sorted(rules)) or "no keys"
                self.fail(f"{prefix}.{key}", table[key], f"unknown key; allowed here: {allowed}")
        out = {}
        for key, rule in rules.items():
            if key not in table:
                if rule.required and not partial:
                    raise SiteError(f"{self.source}: missing key '{prefix}.{key}' ({rule.unit}, {rule.allowed()})")
                continue
            value = table[key]
            if not rule.accepts(value):
                unit = f" in {rule.unit}" if rule.unit not in ("-", "") else ""
                self.fail(f"{prefix}.{key}", value, f"must be {rule.allowed()}{unit}")
            out[key] = float(value) if rule.check not in ("integer", "text") else value
        return out


def _rail(reader: _Reader, data: dict) -> Rail:
    v = reader.values(reader.table(data, "rail"), RAIL, "rail")
    thermal = [k for k in ("temperature_change", "area", "expansion_coefficient") if k in v]
    if "axial_force" in v and thermal:
        reader.fail("rail.axial_force", v["axial_force"], "give either axial_force or temperature_change with area and expansion_coefficient, not both")
    if thermal and len(thermal) != 3:
        missing = sorted({"temperature_change", "area", "expansion_coefficient"} - set(thermal))
        raise SiteError(f"{reader.source}: key 'rail.{thermal[0]}' needs 'rail.{missing[0]}' too (N = E A alpha dT)")
    # Compression positive: a rail hotter than its neutral temperature is compressed.
    force = v.get("axial_force", 0.0)
    if thermal:
        force = v["youngs_modulus"] * v["area"] * v["expansion_coefficient"] * v["temperature_change"]
    return Rail(v["youngs_modulus"], v["second_moment"], v["mass_per_length"], force,
                v.get("loss_factor", 0.0))


def _soil(reader: _Reader, table, where: str) -> Soil:
    if not isinstance(table, dict):
        reader.fail(where, table, "must be a table")
    v = reader.values(table, SOIL, where)
    return Soil(v["youngs_modulus"], v["poisson_ratio"], v["density"], v["damping_ratio"])


def _fem25d(reader: _Reader, table: dict, prefix: str, sleeper: dict) -> Fem25dSubgrade:
    """The cross-section: layers from the top down, blocks over them, domain and mesh."""
    options = reader.values({k: v for k, v in table.items() if k not in ("type", "layer", "block")}, FEM25D, prefix)
    level = options.pop("level", "coupled")
    if level not in ("coupled", "local", "dissertation"):
        reader.fail(f"{prefix}.level", level, "must be 'coupled' (supports interact through the soil), 'local' (each support "
                    "on its own footprint) or 'dissertation' (each support on the footprint under a load moving at the "
                    "train's speed)")
    law = options.pop("damping_law", "causal")
    if law not in ("causal", "hysteretic"):
        reader.fail(f"{prefix}.damping_law", law, "must be 'causal' (the causal counterpart of the layers' damping "
                    "ratios, fit for the time domain) or 'hysteretic' (the same loss at every frequency, as the "
                    "frequency-domain literature uses it; not causal)")
    xi_max = options.pop("max_wavenumber", 10.0)
    # The load reaches the subgrade through the ballast: by default over the sleeper's
    # footprint, wider where the ballast spreads it.
    length = options.pop("interface_length", sleeper["footprint_length"])
    width = options.pop("interface_width", sleeper["footprint_width"])
    spec = MeshSpec(**options)
    items = table.get("layer")
    if not isinstance(items, list) or not items:
        reader.fail(f"{prefix}.layer", items, "must be one or more [[subgrade.layer]] tables, top down, each with bottom (m)")
    layers, top = [], 0.0
    for i, item in enumerate(items):
        where = f"{prefix}.layer[{i}]"
        if not isinstance(item, dict):
            reader.fail(where, item, "must be a table")
        bottom = item.get("bottom")
        if isinstance(bottom, bool) or not isinstance(bottom, (int, float)) or not bottom > top:
            reader.fail(f"{where}.bottom", bottom, f"must be a depth in m below the layer's top ({top:g} m)")
        layers.append(Layer(top, float(bottom), _soil(reader, {k: v for k, v in item.items() if k != "bottom"}, where)))
        top = float(bottom)
    if abs(top - spec.depth) > 1e-9:
        reader.fail(f"{prefix}.layer[{len(items) - 1}].bottom", top, f"the last layer must reach the domain depth ({spec.depth:g} m); deeper ground continues through the absorbing layer")
    blocks = []
    for i, item in enumerate(table.get("block", [])):
        where = f"{prefix}.block[{i}]"
        if not isinstance(item, dict):
            reader.fail(where, item, "must be a table")
        vertices = item.get("vertices")
        ok = isinstance(vertices, list) and len(vertices) >= 3 and all(
            isinstance(p, list) and len(p) == 2 and all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in p) for p in vertices)
        if not ok:
            reader.fail(f"{where}.vertices", vertices, "must be a list of at least three [y, z] points in m")
        rest = {k: v for k, v in item.items() if k != "vertices"}
        if rest.get("air") is True and set(rest) <= {"air", "name"}:
            soil = None
        elif "air" in rest:
            reader.fail(f"{where}.air", rest["air"], "must be true, with no soil keys (air removes the elements)")
        else:
            soil = _soil(reader, rest, where)
        blocks.append(Block(tuple((float(a), float(b)) for a, b in vertices), soil))
    return Fem25dSubgrade(tuple(layers), tuple(blocks), spec, length, width, sleeper["spacing"],
                          coupled=level == "coupled", causal=law == "causal", dissertation=level == "dissertation",
                          xi_max=xi_max)


def _subgrade(reader: _Reader, table: dict, prefix: str, footprint_area: float, base=None, sleeper=None):
    kind = table.get("type", None if base is None else _kind(base))
    if kind == "fem25d":
        if base is not None:
            reader.fail(f"{prefix}.type", kind, "the 2.5D ground is one continuum under the whole track; an override cannot change it")
        return _fem25d(reader, table, prefix, sleeper)
    if base is not None and _kind(base) == "fem25d":
        reader.fail(prefix, table, "the 2.5D ground is one continuum under the whole track; an override cannot change it")
    if kind not in SUBGRADE:
        reader.fail(f"{prefix}.type", kind, f"must be one of {', '.join(repr(k) for k in [*SUBGRADE, 'fem25d'])}")
    params = {k: v for k, v in table.items() if k != "type"}
    partial = base is not None and kind == _kind(base)
    v = reader.values(params, SUBGRADE[kind], prefix, partial=partial)
    if kind == "rigid":
        return RigidSubgrade()
    if partial:
        return replace(base, **v)
    if kind == "spring":
        return SpringSubgrade(v["stiffness"], v["damping"])
    return LysmerSubgrade(v["youngs_modulus"], v["poisson_ratio"], v["density"], footprint_area)


def _kind(subgrade) -> str:
    return {RigidSubgrade: "rigid", SpringSubgrade: "spring", LysmerSubgrade: "lysmer", Fem25dSubgrade: "fem25d"}[type(subgrade)]


def _override(reader: _Reader, item, index: int, base: SupportChain, footprint_area: float) -> Override:
    where = f"override[{index}]"
    if not isinstance(item, dict):
        reader.fail(where, item, "must be a table with first, last and the changed parts")
    rules = {"first": Rule("-", "integer"), "last": Rule("-", "integer"), "note": Rule("-", "text", required=False)}
    head = reader.values({k: item[k] for k in item if k in rules}, rules, where)
    if head["last"] < head["first"]:
        reader.fail(f"{where}.last", head["last"], f"must be >= first ({head['first']})")
    changes = {}
    for part, value in item.items():
        if part in rules:
            continue
        if part not in OVERRIDABLE and part != "subgrade":
            reader.fail(f"{where}.{part}", value, "unknown key; allowed here: ballast, first, last, note, pad, sleeper, subgrade")
        if not isinstance(value, dict):
            reader.fail(f"{where}.{part}", value, "must be a table")
        if part == "subgrade":
            changes["subgrade"] = _subgrade(reader, value, f"{where}.subgrade", footprint_area, base.subgrade)
            continue
        for key, number in reader.values(value, OVERRIDABLE[part], f"{where}.{part}", partial=True).items():
            changes[f"{part}_{key}"] = number
    if not changes:
        raise SiteError(f"{reader.source}: {where} changes nothing; give at least one of pad, sleeper, ballast, subgrade")
    return Override(head["first"], head["last"], replace(base, **changes), head.get("note", ""))


def parse_site(data: dict, source: str) -> Site:
    """Validate a parsed TOML document and build the Site."""
    reader = _Reader(source)
    for key in data:
        if key not in TOP:
            reader.fail(key, data[key], f"unknown key; allowed at top level: {', '.join(sorted(TOP))}")
    head = reader.values({k: data[k] for k in ("name", "description") if k in data},
                         {"name": Rule("-", "text"), "description": Rule("-", "text", required=False)}, "site")
    rail = _rail(reader, data)
    pad = reader.values(reader.table(data, "pad"), PAD, "pad")
    sleeper = reader.values(reader.table(data, "sleeper"), SLEEPER, "sleeper")
    ballast = reader.values(reader.table(data, "ballast"), BALLAST, "ballast")
    area = sleeper["footprint_length"] * sleeper["footprint_width"]
    subgrade = _subgrade(reader, reader.table(data, "subgrade"), "subgrade", area, sleeper=sleeper)
    chain = SupportChain(pad["stiffness"], pad["damping"], sleeper["mass"], ballast["stiffness"],
                         ballast["damping"], ballast["mass"], subgrade)
    items = data.get("override", [])
    if not isinstance(items, list):
        reader.fail("override", items, "must be an array of tables, written [[override]]")
    overrides = tuple(_override(reader, item, i, chain, area) for i, item in enumerate(items))
    taken: dict[int, int] = {}
    for i, ov in enumerate(overrides):
        for m in range(ov.first, ov.last + 1):
            if m in taken:
                reader.fail(f"override[{i}].first", ov.first, f"support {m} is already changed by override[{taken[m]}]; ranges must not overlap")
            taken[m] = i
    return Site(head["name"], head.get("description", ""), source, rail, sleeper["spacing"],
                sleeper["footprint_length"], sleeper["footprint_width"], chain, overrides)


def packaged_sites() -> list[str]:
    return sorted(p.name[:-5] for p in resources.files("fmu_track.sites").iterdir() if p.name.endswith(".toml"))


def load_site(name_or_path: str) -> Site:
    """Load a packaged site by name (e.g. 'kingston-site1') or a site file by path."""
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise SiteError(f"{name_or_path}: no such site file")
        source, text = str(path), path.read_bytes()
    elif name_or_path in packaged_sites():
        source = f"{name_or_path} (packaged)"
        text = resources.files("fmu_track.sites").joinpath(f"{name_or_path}.toml").read_bytes()
    else:
        raise SiteError(f"{name_or_path}: not a site file nor a packaged site; packaged: {', '.join(packaged_sites())}")
    try:
        data = tomllib.loads(text.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SiteError(f"{source}: not valid TOML: {exc}") from None
    return parse_site(data, source)
