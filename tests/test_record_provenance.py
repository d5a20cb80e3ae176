"""A record's provenance: the modal basis is keyed by the catenary alone, and a record made
with other case values is named by the values that differ (not blamed on modal truncation)."""

from __future__ import annotations

import dataclasses
import json
from types import SimpleNamespace as NS

import xarray as xr

from fem.case import case_values, load_case
from fem.model import discretize
from problem.record_header import read_record_header
from problem.setup import ForwardSetup


def test_the_basis_key_holds_the_catenary_only():
    from fem.modal_basis import basis_fingerprint

    case = load_case("ca220-small")
    heavy = dataclasses.replace(
        case, pantograph=dataclasses.replace(case.pantograph, mass=(7.12, 6.0, 5.8 * 1.15))
    )
    faster = dataclasses.replace(
        case, simulation=dataclasses.replace(case.simulation, speed_kmh=200.0)
    )
    softer = dataclasses.replace(
        case, supports=dataclasses.replace(case.supports, messenger_stiffness_z=1e5)
    )
    static = NS(provenance="form_find:x")
    keys = {
        name: basis_fingerprint(discretize(c), static, f_max=20.0)
        for name, c in {"design": case, "heavy": heavy, "faster": faster, "softer": softer}.items()
    }
    assert keys["heavy"] == keys["design"] == keys["faster"]
    assert keys["softer"] != keys["design"]
    assert discretize(heavy).fingerprint() != discretize(case).fingerprint()  # journals differ


def test_a_record_of_other_case_values_names_them(tmp_path):
    case = load_case("ca220-small")
    heavy = dataclasses.replace(
        case, pantograph=dataclasses.replace(case.pantograph, mass=(7.12, 6.0, 6.67))
    )
    rec = tmp_path / "ref.nc"
    xr.Dataset(attrs={"case_values": json.dumps(case_values(heavy))}).to_netcdf(rec)
    setup = NS(case=case)
    why = ForwardSetup.case_mismatch(setup, read_record_header(str(rec)))
    assert why.startswith(f"{rec}: made with other case values than this run's: pantograph.mass")
    assert "6.67" in why and "5.8" in why
    same = tmp_path / "same.nc"
    at_160 = dataclasses.replace(case, simulation=dataclasses.replace(case.simulation,
                                                                      speed_kmh=160.0))  # fmt: skip
    xr.Dataset(attrs={"case_values": json.dumps(case_values(at_160))}).to_netcdf(same)
    assert ForwardSetup.case_mismatch(setup, read_record_header(str(same))) is None
    measured = tmp_path / "measured.nc"
    xr.Dataset(attrs={"speed_kmh": 192.0}).to_netcdf(measured)
    assert ForwardSetup.case_mismatch(setup, read_record_header(str(measured))) is None
