"""Parameter layout: counts, names, order, deviations, files, the paper's as-built reference."""

from __future__ import annotations

import numpy as np
import pytest

from common.errors import UserError
from problem.parameters import (
    TABLE3_MM,
    as_built_reference,
    dropper_keys,
    layout_for,
    read_parameters,
    to_deviations,
    write_parameters,
)
from tests.support.toy import ca220_case as ca220
from tests.support.toy import make_case

# Paper, Table 1: droppers per contact wire in spans 1..22 of the CA-220 section
CA220_DROPPERS = (0, 5, 5, 6, 8, 7, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 7, 5, 5, 0)


def test_ca220_counts():
    case = ca220()
    assert case.n_masts == 23
    ident = layout_for(case, identified_only=True)
    assert len(ident) == 209
    kinds = [p.kind for p in ident.parameters]
    assert kinds.count("L_d") == 176
    assert kinds.count("H_mw") == 11 and kinds.count("H_sa") == 11 and kinds.count("Y_sa") == 11
    full = layout_for(case)
    n_d = 2 * sum(len(s.dropper_x) for s in case.spans)
    assert n_d == 2 * sum(CA220_DROPPERS) == 288
    assert len(full) == n_d + 3 * 21
    assert ident.spans == tuple(range(8, 19)) and ident.masts == tuple(range(8, 19))
    assert full.masts == tuple(range(2, 23))


def test_names_order_bounds_x():
    case = ca220()
    lay = layout_for(case, identified_only=True)
    assert lay.names[:3] == ("L_d.s08.p1.w1", "L_d.s08.p1.w2", "L_d.s08.p2.w1")
    assert lay.names[175] == "L_d.s18.p8.w2"
    assert lay.names[176:179] == ("H_mw.m08", "H_sa.m08", "Y_sa.m08")
    assert lay.names[-1] == "Y_sa.m18"
    assert lay.index("H_sa.m08") == 177
    p = lay["L_d.s08.p3.w1"]
    assert p.lower == -0.025 and p.upper == 0.025
    assert p.x == pytest.approx(case.mast_x[7] + case.spans[7].dropper_x[2])
    assert lay["Y_sa.m10"].upper == 0.05 and lay["Y_sa.m10"].x == pytest.approx(case.mast_x[9])
    assert lay.pairs(8)[2] == ["L_d.s08.p3.w1", "L_d.s08.p3.w2"]
    assert len(lay.groups("pair")) == 88 and len(lay.groups("span")) == 11
    assert lay.groups("mast")["mast12"] == ["H_mw.m12", "H_sa.m12", "Y_sa.m12"]


def test_deviations_and_embedding():
    case = make_case()
    full = layout_for(case)
    ident = layout_for(case, identified_only=True)
    rng = np.random.default_rng(1)
    t = rng.uniform(-0.02, 0.02, len(ident))
    big = full.embed(ident, t)
    np.testing.assert_array_equal(full.restrict(ident, big), t)
    d_full, d_id = to_deviations(case, full, big), to_deviations(case, ident, t)
    for a, b in zip(
        (d_full.dropper, d_full.h_mw, d_full.h_sa, d_full.y_sa),
        (d_id.dropper, d_id.h_mw, d_id.h_sa, d_id.y_sa),
        strict=True,
    ):
        np.testing.assert_array_equal(a, b)
    # (span, position, wire) order and mast indexing
    k = dropper_keys(case).index((3, 2, 2))
    assert d_full.dropper[k] == big[full.index("L_d.s03.p2.w2")]
    assert d_full.h_sa[2] == big[full.index("H_sa.m03")]
    assert d_full.h_mw[0] == 0.0 and d_full.h_mw[-1] == 0.0  # end masts are anchors
    assert d_full.dropper.shape == (2 * 6,) and d_full.y_sa.shape == (case.n_masts,)


def test_as_built_reference_table3():
    case = ca220()
    full = layout_for(case)
    t = as_built_reference(case, seed=7)
    assert t[full.index("H_mw.m07")] == pytest.approx(-0.013)
    assert t[full.index("H_sa.m09")] == pytest.approx(-0.050)
    assert t[full.index("Y_sa.m19")] == pytest.approx(0.028)
    assert t[full.index("H_mw.m18")] == 0.0  # not in Table 3
    for m, v in TABLE3_MM["Y_sa"].items():
        assert t[full.index(f"Y_sa.m{m:02d}")] == pytest.approx(v * 1e-3)
    d = np.array([t[full.index(n)] for n in full.names if n.startswith("L_d.s12")])
    assert d.size == 16 and np.all(np.abs(d) <= 0.025) and np.std(d) > 0.005
    assert all(t[full.index(n)] == 0 for n in full.names if n.startswith("L_d.s07"))
    np.testing.assert_array_equal(t, as_built_reference(case, seed=7))
    assert not np.array_equal(t, as_built_reference(case, seed=8))
    ident = layout_for(case, identified_only=True)
    np.testing.assert_array_equal(as_built_reference(case, 7, ident), full.restrict(ident, t))


def test_as_built_reference_paired_droppers():
    case = ca220()
    full = layout_for(case)
    ind = as_built_reference(case, seed=7)
    par = as_built_reference(case, seed=7, dropper_draw="paired")
    w1 = [n for n in full.names if n.startswith("L_d.s12") and n.endswith(".w1")]
    a = np.array([par[full.index(n)] for n in w1])
    b = np.array([par[full.index(n[:-1] + "2")] for n in w1])
    np.testing.assert_array_equal(a, b)  # both wires of a position alike
    np.testing.assert_array_equal(a, [ind[full.index(n)] for n in w1])  # wire 1's draw
    assert np.std(a) > 0.005
    bracket = [i for i, n in enumerate(full.names) if not n.startswith("L_d")]
    np.testing.assert_array_equal(par[bracket], ind[bracket])
    with pytest.raises(UserError, match="dropper_draw"):
        as_built_reference(case, seed=7, dropper_draw="both")


@pytest.mark.parametrize("suffix", [".nc", ".toml"])
def test_file_roundtrip(tmp_path, suffix):
    case = make_case()
    lay = layout_for(case)
    t = np.random.default_rng(3).uniform(-0.02, 0.02, len(lay))
    path = tmp_path / f"p{suffix}"
    write_parameters(path, lay, t)
    np.testing.assert_array_equal(read_parameters(path, lay), t)


def test_bad_files(tmp_path):
    lay = layout_for(make_case())
    bad = tmp_path / "bad.toml"
    bad.write_text('[parameters]\n"L_d.s02.p1.w1" = 0.03\n')
    with pytest.raises(UserError, match=r"bad.toml: L_d.s02.p1.w1: .*0.03.*\[-0.025, 0.025\] m"):
        read_parameters(bad, lay)
    bad.write_text('[parameters]\n"L_d.s09.p1.w1" = 0.01\n')
    with pytest.raises(UserError, match=r"bad.toml: L_d.s09.p1.w1: unknown parameter"):
        read_parameters(bad, lay)
    bad.write_text('units = "mm"\n[parameters]\n"H_mw.m02" = 10\n')
    with pytest.raises(UserError, match=r"units: must be 'm'"):
        read_parameters(bad, lay)
    nc = tmp_path / "bad.nc"
    t = lay.zeros()
    t[lay.index("Y_sa.m03")] = 0.07
    write_parameters(nc, lay, t)
    with pytest.raises(UserError, match=r"bad.nc: Y_sa.m03: .*\[-0.05, 0.05\] m"):
        read_parameters(nc, lay)
