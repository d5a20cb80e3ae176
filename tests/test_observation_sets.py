"""Observation sets of ``catenary identifiability`` (parsing, no model) and the records check
of Gauss-Newton with several force records."""

from __future__ import annotations

import pytest

from common.errors import UserError
from problem.gn import check_records_agree
from problem.identifiability import parse_observation_set


def test_items_of_a_set():
    s = parse_observation_set("force@192+force@160+contact_height+survey:masts+midspan", 192.0)
    assert s.force_kmh == (192.0, 160.0)
    assert s.height_kmh == (192.0,)  # the set's first force speed
    assert s.surveys == ("masts", "midspan")
    s = parse_observation_set("contact_height@160+survey:every:5", 192.0)
    assert s.force_kmh == () and s.height_kmh == (160.0,) and s.surveys == ("every:5",)
    assert parse_observation_set("force", 250.0).force_kmh == (250.0,)  # the case speed


@pytest.mark.parametrize(
    "text, words",
    [
        ("force@0", ["force@0", "(0, 500]"]),
        ("force@abc", ["force@abc", "km/h"]),
        ("force@192++survey:masts", ["empty item"]),
        ("survey:every:-1", ["DX > 0"]),
        ("every:5", ["unknown item", "survey:every:DX"]),
        ("survey:lidar", ["unknown survey plan 'lidar'", "masts, midspan, droppers, every:DX"]),
    ],
)
def test_a_set_the_case_cannot_produce_names_the_option_and_the_allowed_values(text, words):
    with pytest.raises(UserError) as e:
        parse_observation_set(text, 192.0)
    msg = str(e.value)
    assert msg.startswith("--observables: ") and "\n" not in msg
    for w in words:
        assert w in msg, msg


def test_records_of_one_geometry_agree_and_of_two_do_not():
    check_records_agree([("a/run192.nc", 192.0, "f1"), ("a/run160.nc", 160.0, "f1"),
                         ("measured.csv", 192.0, None)])  # fmt: skip
    with pytest.raises(UserError, match="at the same speed record different geometries"):
        check_records_agree([("run192.nc", 192.0, "f1"), ("other.nc", 192.2, "f2")])
    with pytest.raises(UserError, match="record different geometries"):
        check_records_agree([("run192.nc", 192.0, "f1"), ("run160.nc", 160.0, "f2")])
    with pytest.raises(UserError, match="same file name"):
        check_records_agree([("a/run.nc", 192.0, None), ("b/run.nc", 160.0, None)])
