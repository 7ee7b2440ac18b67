"""Shared fixtures: the bundled examples and the reference data under tests/data."""
import json
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings

import engine

# CI runs the property tests on a fixed sequence of examples, so a run is reproducible;
# local runs keep exploring new ones.
settings.register_profile("ci", derandomize=True)
if os.environ.get("CI"):
    settings.load_profile("ci")


ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
DATA = Path(__file__).resolve().parent / "data"


def load_json(name):
    with open(DATA / name, encoding="utf-8") as fh:
        return json.load(fh)


def published(dataset_id):
    for ds in load_json("published_datasets.json")["datasets"]:
        if ds["id"] == dataset_id:
            return ds
    raise KeyError(dataset_id)


def point_sets(ds):
    """Source and target PointSets of a published dataset."""
    names = [p["name"] for p in ds["points"]]
    src = engine.PointSet.from_array([p["src"] for p in ds["points"]], names=names)
    dst = engine.PointSet.from_array([p["dst"] for p in ds["points"]], names=names)
    return src, dst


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
