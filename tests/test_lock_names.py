"""Locks by the names every output gives the angles: omega, phi and kappa are rx, ry
and rz wherever locks are taken (command line, workbook Settings, function settings)."""
from __future__ import annotations

import json

import numpy as np
import pytest
from test_bad_input_corpus import M_TEXT, R_TEXT, run_case

from coordfit.engine.errors import InputError
from coordfit.engine.models import ModelSpec, lock_names
from coordfit.excel_addin.frontends import udf_core
from coordfit.excel_addin.settings import validated

PAIR = {"m.csv": M_TEXT, "r.csv": R_TEXT}


def _fit_json(tmp_path, *options):
    code, out, err = run_case(tmp_path, PAIR, ["fit", "{d}/m.csv", "{d}/r.csv", "--json",
                                               "--model", "rigid", *options])
    assert code == 0, err
    return json.loads(out)


@pytest.mark.parametrize("aliases, names", [("omega,phi", "rx,ry"), ("phi,kappa", "ry,rz"),
                                            ("OMEGA, kappa", "rx,rz")])
def test_omega_phi_kappa_lock_the_same_rotations(tmp_path, aliases, names):
    a = _fit_json(tmp_path, "--lock", aliases)
    b = _fit_json(tmp_path, "--lock", names)
    assert a["rotation_matrix"] == b["rotation_matrix"] and a["translation"] == b["translation"]
    free = ({"rx", "ry", "rz"} - set(names.split(","))).pop()
    angle = {"rx": 0, "ry": 1, "rz": 2}[free]
    # the one free rotation: the matrix is a rotation about that axis alone
    R = np.array(a["rotation_matrix"])
    assert R[angle, angle] == pytest.approx(1.0, abs=1e-15)
    assert a["dof"] == 3 * 8 - 4


def test_the_function_settings_and_the_workbook_settings_take_the_aliases():
    rows = [["Name", "X", "Y", "Z"]]
    m = rows + [[line.split(",")[0], *map(float, line.split(",")[1:])]
                for line in M_TEXT.strip().splitlines()[1:]]
    r = rows + [[line.split(",")[0], *map(float, line.split(",")[1:])]
                for line in R_TEXT.strip().splitlines()[1:]]
    by_alias = udf_core.fit_table(m, r, "rigid", settings=[["lock", "omega, phi"]])
    by_name = udf_core.fit_table(m, r, "rigid", settings=[["lock", "rx, ry"]])
    assert by_alias == by_name
    assert validated({"lock": "kappa, omega"})["lock"] == ("rz", "rx")


def test_a_lock_name_that_is_neither_is_refused_naming_both_sets(tmp_path):
    code, _, err = run_case(tmp_path, PAIR, ["fit", "{d}/m.csv", "{d}/r.csv", "--lock",
                                             "yaw,phi"])
    assert code == 2
    assert ("yaw cannot be locked: choose from tx, ty, tz, rx, ry, rz (or omega, phi, kappa "
            "for rx, ry, rz)") in err
    with pytest.raises(InputError, match="cannot lock 'yaw': lockable parameters are tx, ty, "
                       r"tz, rx, ry, rz \(or omega, phi, kappa for rx, ry, rz\)"):
        ModelSpec.build("rigid", locked=["yaw"])


def test_one_alias_alone_is_refused_as_one_rotation_is():
    with pytest.raises(InputError) as by_alias:
        ModelSpec.build("rigid", locked=lock_names(["kappa"]))
    with pytest.raises(InputError) as by_name:
        ModelSpec.build("rigid", locked=["rz"])
    assert str(by_alias.value) == str(by_name.value)


def test_the_engine_takes_the_aliases_too():
    assert ModelSpec.build("similarity", locked=["omega", "phi"]).locked == ("rx", "ry")
