"""The packaged Kingston sites reproduce the measurements they were calibrated to
(docs/validation.md), and the uncalibrated ones stay within the spread the spring model
can give."""
import pytest

from cosim.studies import KINGSTON_FIELD, kmh_to_ms, peak_deflection
from fmu_track.site import load_site
from vehicle_models.train import load_train

CALIBRATED = {("kingston-site1", "acela", 193.0), ("kingston-site2", "acela", 237.0)}


@pytest.mark.parametrize("site,train,kmh,field_mm,_", KINGSTON_FIELD)
def test_kingston_deflections(site, train, kmh, field_mm, _):
    d = peak_deflection(load_site(site), load_train(train), kmh_to_ms(kmh))
    error = d.peak_deflection * 1e3 / field_mm - 1
    if (site, train, kmh) in CALIBRATED:
        assert abs(error) < 0.01
    else:
        # Spring subgrade: no soil speed effect yet (issue 3 brings it); 20% is its reach.
        assert abs(error) < 0.20


def test_the_calibration_grid_replaces_pad_and_ballast_on_both_sites():
    from cosim.validation import kingston_rows, pad_ballast_grid

    soft = kingston_rows("kingston-site1", "kingston-site2", pad=100e6, ballast=50e6)
    stiff = kingston_rows("kingston-site1", "kingston-site2", pad=350e6, ballast=200e6)
    packaged = kingston_rows("kingston-site1", "kingston-site2")
    assert all(a["ours_mm"] > p["ours_mm"] > b["ours_mm"] for a, p, b in zip(soft, packaged, stiff))
    grid = pad_ballast_grid("kingston-site1", "kingston-site2", pads=[100e6, 350e6], ballasts=[50e6])
    assert [g["pad_mn_per_m"] for g in grid] == [100, 350]
    assert all(g["largest_error_percent"] >= g["mean_error_percent"] > 0 for g in grid)
    assert all(g["tie_largest_error_percent"] >= g["tie_mean_error_percent"] > 0 for g in grid)
    # The ties move less than the rail, by the pads' compression.
    assert all(0.8 * p["ours_mm"] < p["tie_mm"] < p["ours_mm"] for p in packaged)
