"""The command line: one JSON object with --json, exit status 2 and one line on bad input."""
import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from cosim.cli import main
from fmu_track.site import load_site
from fmu_track.track import receptance


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_receptance_json_matches_the_library(capsys):
    code, out, _ = run(capsys, "receptance", "textbook", "--position", "midspan", "--freqs", "0,100,1424", "--json")
    assert code == 0
    payload = json.loads(out)
    site = load_site("textbook")
    expected = receptance(site.track(), 0.3, 2 * np.pi * np.array([0.0, 100.0, 1424.0]))
    got = np.array(payload["receptance_real_m_per_n"]) + 1j * np.array(payload["receptance_imag_m_per_n"])
    assert np.allclose(got, expected, rtol=1e-12)
    assert payload["position_m"] == 0.3


def test_deflection_json_keys(capsys):
    code, out, _ = run(capsys, "deflection", "kingston-site1", "--train", "acela", "--speed", "193", "--json")
    assert code == 0
    payload = json.loads(out)
    assert payload["speed_kmh"] == 193.0
    assert 1.5 < payload["peak_deflection_mm"] < 3.5
    assert payload["talbot_mm"] > 0
    assert out.count("\n") == 1  # exactly one JSON object


def test_sweep_writes_csv_and_plot(tmp_path, capsys):
    out_csv, out_png = tmp_path / "s.csv", tmp_path / "s.png"
    code, out, err = run(capsys, "sweep", "kingston-site2", "--train", "regional", "--speeds", "100:150:25",
                         "--out", str(out_csv), "--plot", str(out_png), "--json")
    assert code == 0
    payload = json.loads(out)
    rows = list(csv.DictReader(out_csv.open()))
    assert [float(r["speed_kmh"]) for r in rows] == [100.0, 125.0, 150.0]
    assert {"speed_kmh", "peak_deflection_mm", "talbot_mm"} <= set(rows[0])
    assert np.allclose([float(r["peak_deflection_mm"]) for r in rows], payload["peak_deflection_mm"], rtol=1e-5)
    assert out_png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "speed sweep" in err  # the progress bar goes to stderr


def test_demo_cosimulates_and_writes_its_results(tmp_path, capsys):
    code, out, _ = run(capsys, "demo", "--out", str(tmp_path / "demo"), "--json")
    assert code == 0
    assert out.count("\n") == 1
    payload = json.loads(out)
    for key in ("peak_contact_force_kn", "peak_rail_deflection_mm", "steps", "wall_s", "real_time_factor"):
        assert key in payload
    assert payload["steps"] == 20000
    # The Acela power car's static wheel load is 113.6 kN; the class 6 rail adds a little.
    assert 113.6 < payload["peak_contact_force_kn"] < 160
    assert 1.5 < payload["peak_rail_deflection_mm"] < 3.5
    folder = tmp_path / "demo"
    for name in ("track.fmu", "vehicle.fmu", "demo.toml", "results.csv", "summary.json", "contact_forces.png"):
        assert (folder / name).exists(), name
    assert json.loads((folder / "summary.json").read_text())["steps"] == 20000
    header = (folder / "results.csv").read_text().splitlines()[0]
    assert header.startswith('"time","vehicle.')


def test_run_refuses_a_bad_scenario_with_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('step = 1e-4\nduration = 0.01\nalgorithm = "newton"\n[fmu.a]\npath = "a.fmu"\n')
    code, _, err = run(capsys, "run", str(bad))
    assert code == 2
    assert "algorithm" in err and "gauss-seidel" in err and err.count("\n") == 1


@pytest.mark.parametrize("argv,message", [
    (["receptance", "nowhere", "--freqs", "1"], "nowhere: not a site file nor a packaged site"),
    (["build-track", "kingston-site1", "--wheels", "0", "--out", "x.fmu"], "--wheels '0': expected a whole number"),
    (["build-track", "kingston-site1", "--wheels", "4", "--step", "-1", "--out", "x.fmu"], "--step '-1'"),
    (["build-track", "kingston-site1", "--wheels", "4", "--reach", "0", "--out", "x.fmu"], "--reach '0': expected a distance > 0 m"),
    (["build-track", "kingston-site1", "--wheels", "4", "--top-speed", "-5", "--out", "x.fmu"],
     "--top-speed '-5': expected a speed > 0 km/h"),
    (["build-vehicle", "tgv", "--out", "x.fmu"], "tgv"),
    (["build-vehicle", "acela-coach", "--irregularity", "fra:9", "--out", "x.fmu"], "fra:CLASS:SEED"),
    (["run", "missing.toml"], "missing.toml: no such scenario file"),
    (["receptance", "textbook", "--freqs", "1,x"], "--freqs '1,x': expected numbers"),
    (["receptance", "textbook", "--freqs", "-5"], "frequencies must be >= 0 Hz"),
    (["receptance", "textbook", "--position", "rail", "--freqs", "1"], "--position 'rail': expected sleeper, midspan"),
    (["deflection", "textbook", "--train", "acela", "--speed", "0"], "--speed '0': expected one speed > 0 in km/h"),
    (["deflection", "textbook", "--train", "maglev", "--speed", "100"], "maglev: not a train file"),
    (["sweep", "textbook", "--train", "acela", "--speeds", "300:100:10", "--out", "a.csv", "--plot", "a.png"], "need 0 < START <= STOP"),
    (["sweep", "textbook", "--train", "acela", "--speeds", "100-300", "--out", "a.csv", "--plot", "a.png"], "expected START:STOP:STEP"),
    (["deflection", "textbook", "--speed", "100"], "the following arguments are required: --train"),
    (["launch"], "invalid choice: 'launch'"),
    (["soil", "kingston-site1-fem25d", "--freqs", "5", "--receivers", "0.5"], "receivers must lie beside the loaded footprint"),
    (["soil", "textbook", "--freqs", "5", "--receivers", "5"], "subgrade type is not fem25d"),
    (["greens", "textbook"], "subgrade type is not fem25d"),
    (["ground", "kingston-site1", "--train", "acela", "--speed", "193"], "subgrade type is not fem25d; the ground field"),
    (["ground", "kingston-site1-fem25d", "--train", "acela", "--speed", "193,-5"], "--speed '193,-5': speeds must be > 0 km/h"),
    (["stress", "kingston-site1-fem25d", "--train", "acela", "--speeds", "18,x"], "--speeds '18,x': expected numbers"),
    (["stress", "kingston-site1-fem25d", "--train", "maglev", "--speeds", "18"], "maglev: not a train file"),
])
def test_bad_input_exits_2_with_one_line(capsys, argv, message):
    code, out, err = run(capsys, *argv)
    assert code == 2
    assert out == ""
    assert message in err
    assert err.count("\n") == 1


def test_console_script_exit_status(tmp_path):
    ok = subprocess.run([sys.executable, "-m", "cosim.cli", "receptance", "textbook", "--freqs", "10", "--json"],
                        capture_output=True, text=True)
    assert ok.returncode == 0 and json.loads(ok.stdout)["frequencies_hz"] == [10.0]
    bad = subprocess.run([sys.executable, "-m", "cosim.cli", "receptance", "textbook"], capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.startswith("trackfmu: error:")


def test_deflection_history_csv(tmp_path, capsys):
    path = tmp_path / "h.csv"
    code, out, _ = run(capsys, "deflection", "kingston-site1", "--train", "regional", "--speed", "110",
                       "--history", str(path), "--json")
    assert code == 0
    payload = json.loads(out)
    rows = list(csv.DictReader(path.open()))
    assert len(rows[0]) == 1 + 3 + 32  # time; rail at a sleeper and at midspan, that sleeper; 32 axles
    sleeper = max(float(r["sleeper_mm"]) for r in rows)
    assert sleeper <= payload["peak_sleeper_mm"] * (1 + 1e-6)
    assert sleeper >= payload["peak_sleeper_mm"] * 0.999
    under = max(max(float(r[f"under_axle_{j}_mm"]) for r in rows) for j in range(32))
    # The peak over the bay points bounds the interpolated under-axle histories.
    assert under <= payload["peak_deflection_mm"] * (1 + 1e-3)
    assert under >= payload["peak_deflection_mm"] * 0.99


def test_soil_csv_and_plot_writers(tmp_path):
    from cosim.studies import plot_soil, write_soil_csv

    u = np.array([[1e-9 + 2e-10j, 3e-10 - 1e-10j], [5e-10 + 0j, 1e-10 + 1e-11j]])
    write_soil_csv([5.0, 10.0], [4.0, 8.0], u, 0.0, tmp_path / "s.csv")
    rows = list(csv.DictReader((tmp_path / "s.csv").open()))
    assert len(rows) == 4 and rows[1]["y_m"] == "8" and float(rows[1]["imag_m_per_n"]) == -1e-10
    plot_soil([5.0, 10.0], [4.0, 8.0], u, tmp_path / "s.png", "test")
    assert (tmp_path / "s.png").read_bytes()[:4] == b"\x89PNG"


def test_build_track_checks_its_kernels_against_the_moving_load_solution(capsys, tmp_path):
    code, out, _ = run(capsys, "build-track", "kingston-site1", "--wheels", "1", "--step", "5e-4", "--out",
                       str(tmp_path / "track.fmu"), "--check", "150,300", "--top-speed", "320", "--json")
    assert code == 0
    assert json.loads(out)["top_speed_kmh"] == 320.0
    checks = json.loads(out)["kernel_check"]
    assert [c["speed_kmh"] for c in checks] == [150.0, 300.0]
    for c in checks:
        assert 1.5 < c["frequency_domain_mm_per_100kn"] < 2.5  # the spring site under 100 kN
        assert abs(c["peak_difference_percent"]) < 1 and 0 < c["largest_difference_percent"] < 1
    code, _, err = run(capsys, "build-track", "kingston-site1", "--wheels", "1", "--out", str(tmp_path / "x.fmu"),
                       "--check", "150,-3")
    assert code == 2 and "--check '150,-3': speeds must be > 0 km/h" in err
