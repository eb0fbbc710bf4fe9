"""Site and train files: the packaged ones load, and malformed ones fail with a message
that names the file, the key, the value and what is allowed."""
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from fmu_track.site import SiteError, load_site, packaged_sites
from vehicle_models.train import TrainError, load_train, packaged_trains

DOCS = Path(__file__).parents[1] / "docs"

GOOD_SITE = """
name = "t"
[rail]
youngs_modulus = 2.1e11
second_moment = 3.04e-5
mass_per_length = 60.0
[pad]
stiffness = 1.2e8
damping = 3e4
[sleeper]
mass = 170.0
spacing = 0.61
footprint_length = 1.31
footprint_width = 0.28
[ballast]
stiffness = 1e8
damping = 5e4
mass = 450.0
[subgrade]
type = "spring"
stiffness = 2e7
damping = 1e5
"""

FEM_LAYER = """[[subgrade.layer]]
bottom = {}
youngs_modulus = 4e7
poisson_ratio = 0.3
density = 1900.0
damping_ratio = 0.05
"""

GOOD_TRAIN = """
name = "t"
[car.a]
length = 20.0
bogie_spacing = 14.0
axle_spacing = 2.5
axle_load = 1.5e5
[consist]
cars = ["a", "a"]
"""

# (replace this, with this, message pattern); the file name is checked in every case.
SITE_CASES = [
    ('mass_per_length = 60.0', 'mass_per_length = -60.0', r"key 'rail.mass_per_length' = -60.0: must be a number > 0 in kg/m"),
    ('mass = 170.0', 'mass = 0', r"key 'sleeper.mass' = 0: must be a number > 0 in kg"),
    ('spacing = 0.61', 'spacing = 0.0', r"key 'sleeper.spacing' = 0.0: must be a number > 0 in m"),
    ('stiffness = 1.2e8', 'stiffness = -1.2e8', r"key 'pad.stiffness' = -120000000.0: must be a number > 0 in N/m"),
    ('damping = 3e4', 'damping = -1.0', r"key 'pad.damping' = -1.0: must be a number >= 0 in N s/m"),
    ('damping = 5e4', 'damping = "high"', r"key 'ballast.damping' = 'high': must be a number >= 0"),
    ('mass = 450.0', 'mass = true', r"key 'ballast.mass' = True: must be a number > 0"),
    ('youngs_modulus = 2.1e11', 'youngs_modulus = nan', r"key 'rail.youngs_modulus' = nan: must be a number > 0"),
    ('second_moment = 3.04e-5\n', '', r"missing key 'rail.second_moment'"),
    ('[pad]\nstiffness = 1.2e8\ndamping = 3e4\n', '', r"missing table \[pad\]"),
    ('mass_per_length = 60.0', 'mass_per_length = 60.0\nmass_per_lenght = 60.0', r"key 'rail.mass_per_lenght' = 60.0: unknown key; allowed here: area, axial_force"),
    ('name = "t"', 'name = "t"\ntrack_gauge = 1.435', r"key 'track_gauge' = 1.435: unknown key; allowed at top level"),
    ('type = "spring"', 'type = "elastic"', r"key 'subgrade.type' = 'elastic': must be one of 'rigid', 'spring', 'lysmer'"),
    ('type = "spring"\nstiffness = 2e7\ndamping = 1e5', 'type = "lysmer"\nyoungs_modulus = 4e7\npoisson_ratio = 0.5\ndensity = 1900', r"key 'subgrade.poisson_ratio' = 0.5: must be a number in \(-1, 0.5\)"),
    ('type = "spring"\nstiffness = 2e7\ndamping = 1e5', 'type = "lysmer"\nyoungs_modulus = 4e7\npoisson_ratio = -1.0\ndensity = 1900', r"key 'subgrade.poisson_ratio' = -1.0: must be a number in \(-1, 0.5\)"),
    ('type = "spring"\nstiffness = 2e7\ndamping = 1e5', 'type = "rigid"\nstiffness = 2e7', r"key 'subgrade.stiffness' = 20000000.0: unknown key; allowed here: no keys"),
    ('mass_per_length = 60.0', 'mass_per_length = 60.0\naxial_force = 1e5\ntemperature_change = 20\narea = 7.7e-3\nexpansion_coefficient = 1.2e-5', r"key 'rail.axial_force' = 100000.0: give either axial_force or temperature_change"),
    ('mass_per_length = 60.0', 'mass_per_length = 60.0\ntemperature_change = 20', r"key 'rail.temperature_change' needs 'rail.area' too"),
    ('[subgrade]', '[[override]]\nfirst = 5\nlast = 3\n[override.ballast]\nstiffness = 7e3\n[subgrade]', r"key 'override\[0\].last' = 3: must be >= first \(5\)"),
    ('[subgrade]', '[[override]]\nfirst = 5\nlast = 5\n[override.sleeper]\nspacing = 0.5\n[subgrade]', r"key 'override\[0\].sleeper.spacing' = 0.5: unknown key; allowed here: mass"),
    ('[subgrade]', '[[override]]\nfirst = 5\nlast = 5\n[override.ballast]\nstiffness = 0.0\n[subgrade]', r"key 'override\[0\].ballast.stiffness' = 0.0: must be a number > 0"),
    ('[subgrade]', '[[override]]\nfirst = 1.5\nlast = 5\n[override.ballast]\nstiffness = 7e3\n[subgrade]', r"key 'override\[0\].first' = 1.5: must be an integer"),
    ('[subgrade]', '[[override]]\nfirst = 1\nlast = 5\n[subgrade]', r"override\[0\] changes nothing"),
    ('[subgrade]', '[[override]]\nfirst = 1\nlast = 5\n[override.ballast]\nstiffness = 7e3\n[[override]]\nfirst = 5\nlast = 6\n[override.pad]\nstiffness = 5e7\n[subgrade]', r"key 'override\[1\].first' = 5: support 5 is already changed by override\[0\]"),
    ('[subgrade]', '[[override]]\nfirst = 1\nlast = 1\nwheel = 3\n[subgrade]', r"key 'override\[0\].wheel' = 3: unknown key"),
    ('spacing = 0.61', 'spacing = [0.61]', r"key 'sleeper.spacing' = \[0.61\]: must be a number > 0"),
    ('[ballast]', '[ballast]\n[ballast.extra]\n', r"key 'ballast.extra' = \{'stiffness': .*\}: unknown key; allowed here: damping, mass, stiffness"),
    ('name = "t"', 'name = 3', r"key 'site.name' = 3: must be a string"),
    ('[subgrade]\n', 'subgrade = 3\n[nothing]\n', r"unknown key; allowed at top level|key 'subgrade' = 3: must be a table"),
    ('name = "t"', 'name = "t" =', r"not valid TOML"),
    ('type = "spring"\nstiffness = 2e7\ndamping = 1e5', 'type = "fem25d"\ndepth = 10.0', r"key 'subgrade.layer' = None: must be one or more \[\[subgrade.layer\]\] tables"),
    ('type = "spring"\nstiffness = 2e7\ndamping = 1e5', 'type = "fem25d"\ndepth = 10.0\n' + FEM_LAYER.format(5.0) + FEM_LAYER.format(4.0),
     r"key 'subgrade.layer\[1\].bottom' = 4.0: must be a depth in m below the layer's top \(5 m\)"),
    ('type = "spring"\nstiffness = 2e7\ndamping = 1e5', 'type = "fem25d"\ndepth = 10.0\n' + FEM_LAYER.format(5.0),
     r"key 'subgrade.layer\[0\].bottom' = 5.0: the last layer must reach the domain depth \(10 m\)"),
    ('type = "spring"\nstiffness = 2e7\ndamping = 1e5', 'type = "fem25d"\ndepth = 10.0\n' + FEM_LAYER.format(10.0).replace("poisson_ratio = 0.3", "poisson_ratio = 0.5"),
     r"key 'subgrade.layer\[0\].poisson_ratio' = 0.5: must be a number in \(-1, 0.5\)"),
    ('type = "spring"\nstiffness = 2e7\ndamping = 1e5', 'type = "fem25d"\nlevel = "global"\ndepth = 10.0\n' + FEM_LAYER.format(10.0),
     r"key 'subgrade.level' = 'global': must be 'coupled'"),
    ('type = "spring"\nstiffness = 2e7\ndamping = 1e5', 'type = "fem25d"\ndamping_law = "viscous"\ndepth = 10.0\n' + FEM_LAYER.format(10.0),
     r"key 'subgrade.damping_law' = 'viscous': must be 'causal'"),
    ('type = "spring"\nstiffness = 2e7\ndamping = 1e5', 'type = "fem25d"\ndepth = 10.0\n' + FEM_LAYER.format(10.0) + '[[subgrade.block]]\nvertices = [[0, 0], [1, 1]]\nair = true\n',
     r"key 'subgrade.block\[0\].vertices' = \[\[0, 0\], \[1, 1\]\]: must be a list of at least three"),
]

TRAIN_CASES = [
    ('length = 20.0', 'length = -20.0', r"key 'car.a.length' = -20.0: must be a number > 0"),
    ('axle_load = 1.5e5', 'axle_load = 0', r"key 'car.a.axle_load' = 0: must be a number > 0"),
    ('axle_load = 1.5e5', '', r"'car.a' needs exactly one of axle_load \(N, every axle\) or axle_loads"),
    ('axle_load = 1.5e5', 'axle_loads = [1e5, 1e5]', r"key 'car.a.axle_loads' = \[100000.0, 100000.0\]: must have one load per axle \(4\)"),
    ('bogie_spacing = 14.0', 'bogie_spacing = 30.0', r"key 'car.a.axle_positions' = \[.*\]: axles must be in increasing order|must lie within the car"),
    ('cars = ["a", "a"]', 'cars = ["a", "b"]', r"key 'consist.cars' = 'b': unknown car; defined: a"),
    ('cars = ["a", "a"]', 'cars = []', r"key 'consist.cars' = \[\]: must be a non-empty list of car names"),
    ('axle_spacing = 2.5', 'axle_spacing = 2.5\nwheel_diameter = 0.92', r"key 'car.a.wheel_diameter' = 0.92: unknown key"),
    ('bogie_spacing = 14.0\naxle_spacing = 2.5', 'axle_positions = [3.0, 1.0]', r"key 'car.a.axle_positions' = \[3.0, 1.0\]: axles must be in increasing order"),
    ('name = "t"', 'name = "t"\nspeed = 3', r"key 'speed' = 3: unknown key; allowed at top level"),
    ('[consist]\ncars = ["a", "a"]', '', r"missing key 'consist'"),
]


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_the_good_files_load(tmp_path):
    site = load_site(str(_write(tmp_path, "site.toml", GOOD_SITE)))
    assert site.spacing == 0.61 and site.support.subgrade.stiffness == 2e7
    train = load_train(str(_write(tmp_path, "train.toml", GOOD_TRAIN)))
    assert train.axle_positions().tolist() == [0.0, 2.5, 14.0, 16.5, 20.0, 22.5, 34.0, 36.5]


@pytest.mark.parametrize("old,new,message", SITE_CASES)
def test_malformed_site_files(tmp_path, old, new, message):
    assert old in GOOD_SITE
    path = _write(tmp_path, "bad-site.toml", GOOD_SITE.replace(old, new, 1))
    with pytest.raises(SiteError) as err:
        load_site(str(path))
    text = str(err.value)
    assert text.startswith(str(path) + ": ")
    assert re.search(message, text), text
    assert "\n" not in text


@pytest.mark.parametrize("old,new,message", TRAIN_CASES)
def test_malformed_train_files(tmp_path, old, new, message):
    assert old in GOOD_TRAIN
    path = _write(tmp_path, "bad-train.toml", GOOD_TRAIN.replace(old, new, 1))
    with pytest.raises(TrainError) as err:
        load_train(str(path))
    text = str(err.value)
    assert text.startswith(str(path) + ": ")
    assert re.search(message, text), text


def test_unknown_names_and_missing_files_list_what_exists(tmp_path):
    with pytest.raises(SiteError, match="packaged: kingston-site1, kingston-site1-fem25d, kingston-site2, kingston-site2-fem25d, textbook"):
        load_site("kingston-site3")
    with pytest.raises(SiteError, match="no such site file"):
        load_site(str(tmp_path / "missing.toml"))
    with pytest.raises(TrainError, match="packaged: acela, regional"):
        load_train("tgv")


def test_packaged_sites_and_trains():
    assert packaged_sites() == ["kingston-site1", "kingston-site1-fem25d", "kingston-site2", "kingston-site2-fem25d", "textbook"]
    assert packaged_trains() == ["acela", "regional"]
    acela, regional = load_train("acela"), load_train("regional")
    assert len(acela.cars) == 8 and len(acela.axle_loads()) == 32
    assert abs(acela.length - (2 * 21.219 + 6 * 26.645)) < 1e-9
    assert abs(acela.axle_loads()[0] / 9.80665 - 23175) < 0.1  # Table 3-3
    assert len(regional.cars) == 8 and abs(regional.axle_loads()[0] / 9.80665 - 22908) < 0.1
    # power car: axles 2.849 m apart in a bogie, bogie centres 10.744 m apart
    x = acela.axle_positions()
    assert np.allclose(np.diff(x[:4]), [2.849, 10.744 - 2.849, 2.849])


def test_overrides_and_thermal_force(tmp_path):
    text = GOOD_SITE.replace("mass_per_length = 60.0", "mass_per_length = 60.0\ntemperature_change = 30\narea = 7.67e-3\nexpansion_coefficient = 1.15e-5")
    text = text.replace("[subgrade]", '[[override]]\nfirst = 10\nlast = 12\nnote = "hanging ties"\n[override.ballast]\nstiffness = 7e3\n[subgrade]')
    site = load_site(str(_write(tmp_path, "site.toml", text)))
    assert abs(site.rail.axial_force - 2.1e11 * 7.67e-3 * 1.15e-5 * 30) < 1e-6  # compression positive
    track = site.track()
    assert sorted(track.overrides) == [10, 11, 12]
    assert track.chain(11).ballast_stiffness == 7e3 and track.chain(11).pad_stiffness == 1.2e8
    assert track.chain(9) is track.support


@pytest.mark.parametrize("doc,loader", [("site-format.md", load_site), ("train-format.md", load_train)])
def test_the_documented_examples_load(tmp_path, doc, loader):
    text = (DOCS / doc).read_text()
    blocks = re.findall(r"```toml\n(.*?)```", text, flags=re.S)
    assert blocks
    for i, block in enumerate(blocks):
        tomllib.loads(block)
        loader(str(_write(tmp_path, f"example{i}.toml", block)))

