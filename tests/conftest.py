"""Shared fixtures: the paper's two systems."""

import pytest

import tetherlift as tl


@pytest.fixture(scope="session")
def circular_system() -> tl.TetherSystem:
    """Circular case of the paper: 86,000 / 23,100 / 500 kg, 10 m to 100 km."""
    return tl.TetherSystem(86_000.0, 23_100.0, 500.0, initial_length_m=10.0, max_length_km=100.0)


@pytest.fixture(scope="session")
def circular_orbit() -> tl.InitialOrbit:
    """R = 7516 km, e = 0."""
    return tl.InitialOrbit(7516.0, 0.0)


@pytest.fixture(scope="session")
def elliptic_system() -> tl.TetherSystem:
    """Table 1 system: 1e5 / 500 / 500 kg, l_max = 100 km."""
    return tl.TetherSystem(1e5, 500.0, 500.0, initial_length_m=10.0, max_length_km=100.0)
