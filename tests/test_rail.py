import numpy as np
import pytest

from fmu_track.rail import Rail, element_stiffness, subdivisions


def hermite_stiffness(ei, length):
    """The textbook static beam element on [u0, u0', uL, uL']."""
    L = length
    return ei / L**3 * np.array([[12, 6 * L, -12, 6 * L], [6 * L, 4 * L * L, -6 * L, 2 * L * L],
                                 [-12, -6 * L, 12, -6 * L], [6 * L, 2 * L * L, -6 * L, 4 * L * L]])


@pytest.mark.parametrize("length", [0.05, 0.3, 0.61, 2.0])
def test_static_element_is_the_hermite_beam(length):
    rail = Rail(2.1e11, 3.04e-5, 60.0)
    k = element_stiffness(rail, [0.0], length)[0]
    ref = hermite_stiffness(rail.bending_stiffness, length)
    assert np.abs(k - ref).max() <= 1e-9 * np.abs(ref).max()


def test_axial_force_adds_the_geometric_stiffness():
    # For small N the exact element is K_Hermite - N K_geometric with the consistent
    # geometric matrix (1/30L)[36, 3L, -36, 3L; 3L, 4L^2, -3L, -L^2; ...].
    L, n = 0.6, 1.0e3
    rail = Rail(2.1e11, 3.04e-5, 60.0, n)
    kg = 1 / (30 * L) * np.array([[36, 3 * L, -36, 3 * L], [3 * L, 4 * L * L, -3 * L, -L * L],
                                  [-36, -3 * L, 36, -3 * L], [3 * L, -L * L, -3 * L, 4 * L * L]])
    k = element_stiffness(rail, [0.0], L)[0].real
    change = k - hermite_stiffness(rail.bending_stiffness, L)
    assert np.allclose(change, -n * kg, rtol=1e-4, atol=1e-6 * n)


def test_consistent_mass_at_low_frequency():
    # K(omega) ~ K - omega^2 M for small omega, M the consistent mass (m L / 420)[...].
    L, m = 0.5, 60.0
    rail = Rail(2.1e11, 3.04e-5, m)
    mass = m * L / 420 * np.array([[156, 22 * L, 54, -13 * L], [22 * L, 4 * L * L, 13 * L, -3 * L * L],
                                   [54, 13 * L, 156, -22 * L], [-13 * L, -3 * L * L, -22 * L, 4 * L * L]])
    w = 20.0
    k = element_stiffness(rail, [w], L)[0].real
    change = k - hermite_stiffness(rail.bending_stiffness, L)
    assert np.allclose(change, -w**2 * mass, rtol=1e-3, atol=1e-9)


def test_element_stiffness_is_symmetric_at_all_frequencies():
    rail = Rail(2.1e11, 3.04e-5, 60.0, 5e5)
    omega = 2 * np.pi * np.array([0.0, 10.0, 300.0, 1500.0])
    k = element_stiffness(rail, omega, 0.3)
    assert np.abs(k - np.swapaxes(k, 1, 2)).max() <= 1e-10 * np.abs(k).max()


def test_elements_are_split_below_the_clamped_pole():
    rail = Rail(2.1e11, 3.04e-5, 60.0)
    assert subdivisions(rail, 0.0, 0.61) == 1
    n = subdivisions(rail, 2 * np.pi * 5000, 0.61)
    assert float(rail.free_wavenumber(2 * np.pi * 5000)) * 0.61 / n <= 3.0
    # Each gap by its own length: an eighth of a bay needs no split at 5 kHz.
    assert n > 1 and list(subdivisions(rail, 2 * np.pi * 5000, [0.61, 0.61 / 8])) == [n, 1]
