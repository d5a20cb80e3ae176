"""The five algorithms as schedules over the CA-220 identified layout."""

from __future__ import annotations

import pytest

from common.errors import UserError
from inverse.bo.schedules import Repeat, ScheduleConfig, Step, build_schedule
from problem.parameters import layout_for
from tests.support.toy import ca220_case as ca220


@pytest.fixture(scope="module")
def lay():
    return layout_for(ca220(), identified_only=True)


def test_a1(lay):
    s = build_schedule(lay, "A1", ScheduleConfig(max_outer=5))
    assert len(s.body) == 1 and isinstance(s.body[0], Repeat) and s.body[0].max_passes == 5
    steps = s.steps()
    assert len(steps) == 11 + 88
    assert steps[0].names == ("H_mw.m08", "H_sa.m08", "Y_sa.m08")
    assert steps[10].label == "mast 18"
    assert steps[11].names == ("L_d.s08.p1.w1", "L_d.s08.p1.w2")
    assert steps[-1].names == ("L_d.s18.p8.w1", "L_d.s18.p8.w2")
    assert all(st.window == "global" for st in steps)
    # every identified variable is covered exactly once per pass
    names = [n for st in steps for n in st.names]
    assert sorted(names) == sorted(lay.names)


def test_a2_a3(lay):
    a2 = build_schedule(lay, "A2").steps()
    assert [st.label for st in a2[:3]] == ["mast 8", "span 8 pair 1", "span 8 pair 2"]
    assert a2[9].label == "mast 9" and len(a2) == 99
    a3 = build_schedule(lay, "A3")
    assert len(a3.body) == 11 and all(isinstance(r, Repeat) for r in a3.body)
    first = a3.body[0].body
    assert [st.label for st in first][0] == "mast 8" and first[-1].label == "mast 9"
    assert len(first) == 10
    assert a3.body[-1].body[-1].label == "span 18 pair 8"  # mast 19 is not a variable
    assert len(a3.steps()) == 11 * 10 - 1


def test_a4_a5(lay):
    a4 = build_schedule(lay, "a4", ScheduleConfig(max_inner=7))
    assert a4.algorithm == "A4" and len(a4.body) == 11
    assert all(r.until == "global" and r.max_passes == 7 for r in a4.body)
    st = a4.steps()
    assert len(st) == 88 and all(len(x.names) == 2 and x.window == "global" for x in st)
    a5 = build_schedule(lay, "A5")
    assert a5.body[3].until == "span 11"
    assert {x.window for x in a5.body[3].body} == {"span 11"}
    assert all(isinstance(x, Step) for x in a5.body[3].body)


def test_bad_algorithm_and_config(lay):
    with pytest.raises(UserError, match="A1, A2, A3, A4, A5"):
        build_schedule(lay, "A6")
    with pytest.raises(UserError, match="schedule.max_inner"):
        ScheduleConfig(max_inner=0)
    with pytest.raises(UserError, match="schedule.tol: unknown key"):
        ScheduleConfig.from_dict({"tol": 1})
