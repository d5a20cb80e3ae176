"""problem.line: the line manifest, section input hashes, the tiling of the line, the line
dataset."""

from __future__ import annotations

import math

import numpy as np
import pytest
import xarray as xr

from problem.line.dataset import SectionResult, line_dataset, section_result_from_dataset
from problem.line.inputs import section_inputs_hash, sections_to_run
from problem.line.manifest import LineManifestError, parse_line_manifest, section_config
from problem.line.tiling import (
    ANCHOR,
    OVERLAP,
    SectionSpans,
    identified_spans,
    section_span_offsets,
    tile_line,
    tiling_table,
    unidentified_spans,
)

BUILTIN = ("ca220", "ca220-small")


def _files(tmp_path):
    for name, text in {
        "r1.nc": "record one",
        "r2.nc": "record two",
        "survey.nc": "survey",
        "case.toml": "[case]\nname = 'x'\n",
        "a4.toml": "[bo]\nn_calls = 8\n",
    }.items():
        (tmp_path / name).write_text(text)


GOOD = """
[line]
name = "demo"
overlap_spans = 3

[[section]]
name = "s01"
case = "ca220-small"
records = ["r1.nc", "r2.nc"]
survey = "survey.nc"
algorithm = "A4"
config = {bo = {n_calls = 8}, schedule = {max_inner = 1}}

[[section]]
name = "s02"
case = "case.toml"
records = "r2.nc"
algorithm = "GN"
config = "a4.toml"
"""


def _manifest(tmp_path, text):
    path = tmp_path / "line.toml"
    path.write_text(text)
    return path


def test_parse_manifest(tmp_path):
    _files(tmp_path)
    m = parse_line_manifest(_manifest(tmp_path, GOOD), builtin_cases=BUILTIN)
    assert m.name == "demo" and m.overlap_spans == 3
    s1, s2 = m.sections
    assert (s1.name, s1.case, s1.case_path, s1.algorithm) == ("s01", "ca220-small", None, "A4")
    assert s1.records == (tmp_path / "r1.nc", tmp_path / "r2.nc")
    assert s1.survey == tmp_path / "survey.nc"
    assert section_config(s1) == {"bo": {"n_calls": 8}, "schedule": {"max_inner": 1}}
    assert s2.case_path == tmp_path / "case.toml" and s2.records == (tmp_path / "r2.nc",)
    assert s2.survey is None and s2.config_path == tmp_path / "a4.toml"
    assert section_config(s2) == {"bo": {"n_calls": 8}}


def test_manifest_defaults_and_builtin_cases_from_fem(tmp_path):
    _files(tmp_path)
    text = '[[section]]\nname = "a"\ncase = "ca220"\nrecords = "r1.nc"\nalgorithm = "A1"\n'
    m = parse_line_manifest(_manifest(tmp_path, text))  # built-in names from fem.case
    assert m.name == "line" and m.overlap_spans == 0
    assert m.sections[0].case_path is None and section_config(m.sections[0]) == {}


@pytest.mark.parametrize(
    "edit, where, key, problem",
    [
        (('name = "s02"', 'name = "s01"'), "section 2 ('s01')", "name", "earlier section"),
        (('algorithm = "GN"', 'algorithm = "A9"'), "section 2 ('s02')", "algorithm", "A1, A2"),
        (('records = "r2.nc"', 'records = "nope.nc"'), "section 2 ('s02')", "records", "no such"),
        (('records = "r2.nc"', "records = []"), "section 2 ('s02')", "records", "required"),
        (('case = "case.toml"', 'case = "ca999"'), "section 2 ('s02')", "case", "no such file"),
        (('survey = "survey.nc"', "survey = 3"), "section 1 ('s01')", "survey", "file path"),
        (('config = "a4.toml"', 'config = "r1.nc"'), "section 2 ('s02')", "config", ".toml"),
        (('algorithm = "GN"', 'algorithm = "GN"\nv = 3'), "section 2 ('s02')", "v", "unknown"),
        (('name = "s02"', 'name = "s 2"'), "section 2", "name", "letters"),
        (("overlap_spans = 3", "overlap_spans = -1"), "[line]", "overlap_spans", "0..10"),
        (("overlap_spans = 3", "overlap = 3"), "[line]", "overlap", "unknown key"),
    ],
)  # fmt: skip
def test_manifest_errors_name_file_section_key(tmp_path, edit, where, key, problem):
    _files(tmp_path)
    old, new = edit
    assert old in GOOD
    path = _manifest(tmp_path, GOOD.replace(old, new, 1))
    with pytest.raises(LineManifestError) as e:
        parse_line_manifest(path, builtin_cases=BUILTIN)
    msg = str(e.value)
    assert msg.startswith(f"{path}: {where}: {key}: "), msg
    assert problem in msg


def test_manifest_file_errors(tmp_path):
    with pytest.raises(LineManifestError, match="no such manifest"):
        parse_line_manifest(tmp_path / "missing.toml", builtin_cases=BUILTIN)
    with pytest.raises(LineManifestError, match="not valid TOML"):
        parse_line_manifest(_manifest(tmp_path, "[[section]\n"), builtin_cases=BUILTIN)
    with pytest.raises(LineManifestError, match="at least one"):
        parse_line_manifest(_manifest(tmp_path, "[line]\n"), builtin_cases=BUILTIN)
    # a user error: the CLI's handler catches it
    from common.errors import UserError

    assert issubclass(LineManifestError, UserError)


def test_inputs_hash_follows_contents_not_paths(tmp_path):
    _files(tmp_path)
    m = parse_line_manifest(_manifest(tmp_path, GOOD), builtin_cases=BUILTIN)
    h1, h2 = (section_inputs_hash(s) for s in m.sections)
    assert len(h1) == 64 and h1 != h2
    assert section_inputs_hash(m.sections[0]) == h1  # deterministic
    # the same contents elsewhere under other names: same hash
    other = tmp_path / "moved"
    other.mkdir()
    _files(other)
    (other / "renamed.nc").write_text("record one")
    text = GOOD.replace('["r1.nc", "r2.nc"]', '["renamed.nc", "r2.nc"]')
    text = text.replace("{bo = {n_calls = 8}, schedule = {max_inner = 1}}",
                        "{schedule = {max_inner = 1}, bo = {n_calls = 8}}")  # fmt: skip
    moved = parse_line_manifest(_manifest(other, text), builtin_cases=BUILTIN)
    assert section_inputs_hash(moved.sections[0]) == h1
    # one byte of a record, the survey, the config, the case file or the algorithm: new hash
    (other / "renamed.nc").write_text("record onE")
    assert section_inputs_hash(moved.sections[0]) != h1
    (other / "renamed.nc").write_text("record one")
    (other / "survey.nc").write_text("survey2")
    assert section_inputs_hash(moved.sections[0]) != h1
    (other / "case.toml").write_text("[case]\nname = 'y'\n")
    assert section_inputs_hash(moved.sections[1]) != h2
    (other / "case.toml").write_text("[case]\nname = 'x'\n")
    assert section_inputs_hash(moved.sections[1]) == h2
    (other / "a4.toml").write_text("[bo]\nn_calls = 9\n")
    assert section_inputs_hash(moved.sections[1]) != h2
    swapped = GOOD.replace('records = ["r1.nc", "r2.nc"]', 'records = ["r2.nc", "r1.nc"]')
    s = parse_line_manifest(_manifest(tmp_path, swapped), builtin_cases=BUILTIN).sections[0]
    assert section_inputs_hash(s) != h1  # record order is part of the input
    a5 = GOOD.replace('algorithm = "A4"', 'algorithm = "A5"')
    s = parse_line_manifest(_manifest(tmp_path, a5), builtin_cases=BUILTIN).sections[0]
    assert section_inputs_hash(s) != h1


def _two_sections(identified_a=range(8, 19), identified_b=range(8, 19)):
    return [
        SectionSpans("A", 22, tuple(identified_a)),
        SectionSpans("B", 22, tuple(identified_b)),
    ]


def test_tiling_two_sections_sector_8_to_18():
    secs = _two_sections()
    assert section_span_offsets(secs, 3) == {"A": 0, "B": 19}
    tiling = tile_line(secs, overlap_spans=3)
    assert len(tiling) == 41
    assert sum(t.identified for t in tiling) == 22
    by_span = {t.line_span: t for t in tiling}
    assert by_span[1].reason == ANCHOR and by_span[1].sections == (("A", 1),)
    assert by_span[5].reason == "outside the identified sector of A (spans 8-18)"
    assert by_span[8].identified_by == ("A",) and by_span[8].reason == ""
    assert by_span[19].reason.startswith("outside the identified sector of A")
    assert by_span[20].sections == (("A", 20), ("B", 1)) and by_span[20].reason == ANCHOR
    assert by_span[21].reason == OVERLAP
    assert by_span[22].reason == ANCHOR  # A's anchor span, B's span 3
    assert by_span[27].sections == (("B", 8),) and by_span[27].identified_by == ("B",)
    assert by_span[41].reason == ANCHOR
    un = unidentified_spans(tiling)
    assert [t.line_span for t in un] == [*range(1, 8), *range(19, 27), *range(38, 42)]
    table = tiling_table(tiling)
    assert "22 of 41 line spans identified." in table
    assert "| 2-7 | A span 2 to A span 7 | outside the identified sector of A" in table
    assert "| 21 | A span 21, B span 2 | " + OVERLAP + " |" in table


def test_tiling_double_identification_and_custom_anchors():
    secs = [
        SectionSpans("A", 10, tuple(range(2, 10))),  # identifies up to its span 9
        SectionSpans("B", 8, tuple(range(2, 8)), anchor=(1,)),  # last span not an anchor
    ]
    tiling = tile_line(secs, overlap_spans=2)  # A9, A10 = B1, B2
    by_span = {t.line_span: t for t in tiling}
    assert len(tiling) == 16
    assert by_span[9].identified_by == ("A",) and by_span[9].reason == ""
    assert by_span[10].identified_by == ("B",) and by_span[10].sections == (("A", 10), ("B", 2))
    assert by_span[16].reason.startswith("outside the identified sector of B (spans 2-7)")
    secs[0] = SectionSpans("A", 10, tuple(range(2, 11)))
    by_span = {t.line_span: t for t in tile_line(secs, overlap_spans=2)}
    assert by_span[10].identified_by == ("A", "B") and "both sections" in by_span[10].reason
    assert by_span[10].identified


def test_tiling_rejects_impossible_layouts():
    with pytest.raises(ValueError, match="overlap_spans=22"):
        tile_line(_two_sections(), overlap_spans=22)
    with pytest.raises(ValueError, match=r"spans \[23\] outside 1..22"):
        tile_line(_two_sections(identified_b=[8, 23]), overlap_spans=3)


def _result(section, names, error=True, std=False):
    n = len(names)
    est = tuple(0.001 * (i + 1) for i in range(n))
    return SectionResult(
        section,
        tuple(names),
        est,
        tuple(-0.0001 * (i + 1) for i in range(n)) if error else None,
        tuple(0.0005 for _ in range(n)) if std else None,
        {"algorithm": "A4", "initial_error": 50.0, "best_error": 15.5, "inputs_hash": "ab" * 32},
    )


def test_line_dataset_sections_of_different_sizes(tmp_path):
    a = _result("s01", ["L_d.s08.p1.w1", "L_d.s08.p1.w2", "H_mw.m08", "Y_sa.m09"], std=True)
    b = _result("s02", ["L_d.s03.p2.w1", "H_sa.m04"], error=False)
    ds = line_dataset([a, b], span_offsets={"s01": 0, "s02": 19}, failures={"s03": "boom"})
    assert ds.sizes == {"parameter": 6, "line_section": 3}
    assert list(ds.parameter.values[:2]) == ["s01:L_d.s08.p1.w1", "s01:L_d.s08.p1.w2"]
    assert list(ds.section.values) == ["s01"] * 4 + ["s02"] * 2
    assert list(ds.kind.values) == ["L_d", "L_d", "H_mw", "Y_sa", "L_d", "H_sa"]
    assert list(ds.span.values) == [8, 8, 0, 0, 3, 0]
    assert list(ds.mast.values) == [0, 0, 8, 9, 0, 4]
    assert list(ds.line_span.values) == [8, 8, 0, 0, 22, 0]
    assert list(ds.line_mast.values) == [0, 0, 8, 9, 0, 23]
    np.testing.assert_allclose(ds.estimate.values, [0.001, 0.002, 0.003, 0.004, 0.001, 0.002])
    assert np.isnan(ds.error.values[4:]).all() and ds.error.values[1] == pytest.approx(-0.0002)
    assert np.isnan(ds.posterior_std.values[4:]).all() and ds.posterior_std.values[0] == 0.0005
    assert ds.estimate.attrs["units"] == "m" and ds.section_best_error.attrs["units"] == "N"
    assert list(ds.section_status.values) == ["finished", "finished", "failed: boom"]
    assert math.isnan(float(ds.section_best_error.sel(line_section="s03")))
    assert float(ds.section_best_error.sel(line_section="s02")) == 15.5
    # per-section selection, and a netCDF round trip
    assert ds.where(ds.section == "s02", drop=True).sizes["parameter"] == 2
    path = tmp_path / "line.nc"
    ds.to_netcdf(path)
    with xr.open_dataset(path) as back:
        xr.testing.assert_identical(back.load(), ds)


def test_line_dataset_input_errors():
    a = _result("s01", ["L_d.s08.p1.w1"])
    with pytest.raises(ValueError, match="given twice"):
        line_dataset([a, a])
    with pytest.raises(ValueError, match="neither"):
        line_dataset([_result("s01", ["theta_0"])])
    bad = SectionResult("s01", ("H_mw.m08",), (0.0, 1.0))
    with pytest.raises(ValueError, match="2 values, not 1"):
        line_dataset([bad])
    assert "line_span" not in line_dataset([a]).coords  # no offsets given


def test_section_result_from_identify_dataset():
    names = ["L_d.s08.p1.w1", "H_mw.m08"]
    ds = xr.Dataset(
        {
            "estimate": ("parameter", [0.004, -0.01], {"units": "m"}),
            "error": ("parameter", [-0.001, 0.01], {"units": "m"}),
            "initial_error": ((), 40.0),
            "best_error": ((), 3.5),
        },
        coords={"parameter": names},
        attrs={"algorithm": "A5"},
    )
    r = section_result_from_dataset(ds, "s07", inputs_hash="cd" * 32)
    assert r.names == tuple(names) and r.estimate == (0.004, -0.01)
    assert r.error == pytest.approx((-0.001, 0.01)) and r.posterior_std is None
    assert r.attrs == {"algorithm": "A5", "initial_error": 40.0, "best_error": 3.5,
                       "inputs_hash": "cd" * 32}  # fmt: skip
    out = line_dataset([r])
    assert list(out.section_algorithm.values) == ["A5"]


def test_identified_spans_from_parameter_names():
    names = ["H_mw.m08", "L_d.s09.p1.w1", "L_d.s08.p2.w2", "L_d.s09.p3.w1", "Y_sa.m19"]
    assert identified_spans(names) == (8, 9)
    assert identified_spans(["H_sa.m04"]) == ()


def test_rerun_skips_only_sections_with_matching_inputs(tmp_path):
    _files(tmp_path)
    m = parse_line_manifest(_manifest(tmp_path, GOOD), builtin_cases=BUILTIN)
    s1, s2 = m.sections
    finished = {"s01": section_inputs_hash(s1), "s02": section_inputs_hash(s2)}
    assert sections_to_run(m.sections, finished) == ([], [s1, s2])
    (tmp_path / "a4.toml").write_text("[bo]\nn_calls = 20\n")  # s02's config fixed
    assert sections_to_run(m.sections, finished) == ([s2], [s1])
    assert sections_to_run(m.sections, {"s01": "stale"}) == ([s1, s2], [])
