"""Shared fixtures: the bundled examples and the reference data under tests/data."""
import os

import numpy as np
import pytest
from hypothesis import settings

from coordfit import engine

from helpers import EXAMPLES

pytest_plugins = ["skip_guard"]  # under CI, a skip the allowlist does not name fails the run

# CI runs the property tests on a fixed sequence of examples, so a run is reproducible;
# local runs keep exploring new ones.
settings.register_profile("ci", derandomize=True)
if os.environ.get("CI"):
    settings.load_profile("ci")



@pytest.fixture(scope="session")
def table1():
    """Li et al. (2015) Table 1: measured and reference points (mm)."""
    return (engine.read_points(EXAMPLES / "seed1_measured.csv"),
            engine.read_points(EXAMPLES / "seed1_reference.csv"))


@pytest.fixture(scope="session")
def fu_example():
    """Fu et al.: the 3-point example (before, after)."""
    return (engine.read_points(EXAMPLES / "seed2_before.csv"),
            engine.read_points(EXAMPLES / "seed2_after.csv"))


@pytest.fixture
def rng():
    return np.random.default_rng(20261212)


@pytest.fixture
def proj_search(monkeypatch):
    """``add(folder)`` puts a folder into PROJ's search path for the test (PROJ_DATA, as
    a user sets it, and pyproj's data directories), so that a pipeline naming its geoid
    grid by its file name runs; pyproj's data directories are restored afterwards."""
    import pyproj

    before = pyproj.datadir.get_data_dir()
    folders: list = []

    def add(folder):
        folders.append(str(folder))
        monkeypatch.setenv("PROJ_DATA", os.pathsep.join(folders))
        pyproj.datadir.append_data_dir(str(folder))

    yield add
    pyproj.datadir.set_data_dir(before)
