"""A line of three ca220-small sections (different seeds), one with a broken record: two
finish, one fails with its error in the summary; a rerun with the record fixed runs only that
one (the others' inputs hash matches their finished result). Section s3 is identified by
Gauss-Newton from its force record and survey: its posterior std is in the line dataset (NaN
for the BO sections). A survey given to a BO section is a one-line error."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import xarray as xr

from catenary.cli import main
from tests.conftest import FE_F_MAX_HZ
from tests.support.line_fe import A4_SECTION_CONFIG


@pytest.mark.slow
def test_line_of_three_sections_with_one_failure_and_a_rerun(
    fe_reference, second_reference, tmp_path
):
    _, cache, ref3 = fe_reference
    refs = {"s1": ref3, "s2": tmp_path / "s2.nc", "s3": tmp_path / "s3.nc"}
    shutil.copy(second_reference, refs["s2"])  # seed 4
    argv = ["synth", "ca220-small", "--seed", "5", "--dropper-spans", "3:3"]
    argv += ["--f-max", str(FE_F_MAX_HZ), "--cache-dir", str(cache), "--out", str(refs["s3"])]
    assert main([*argv, "--survey", "masts+midspan", "--survey-std", "2e-3"]) == 0
    good_s2 = tmp_path / "s2-good.nc"
    shutil.copy(refs["s2"], good_s2)
    with xr.open_dataset(good_s2) as ds:  # the broken record: force in kN
        bad = ds.load()
    for v in ("contact_force", "contact_force_filtered"):
        bad[v].attrs["units"] = "kN"
    bad.to_netcdf(refs["s2"])
    (tmp_path / "a4.toml").write_text(A4_SECTION_CONFIG)
    manifest = tmp_path / "line.toml"
    manifest.write_text(
        '[line]\nname = "test line"\noverlap_spans = 1\n'
        + "".join(
            f'[[section]]\nname = "{n}"\ncase = "ca220-small"\nrecords = ["{refs[n]}"]\n'
            'algorithm = "A4"\nconfig = "a4.toml"\n'
            for n in ("s1", "s2")
        )
        + f'[[section]]\nname = "s3"\ncase = "ca220-small"\nrecords = ["{refs["s3"]}"]\n'
        f'survey = "{tmp_path / "s3.survey.csv"}"\nalgorithm = "GN"\n'
        "config = {gn = {window_size = 1, max_iterations = 1, max_swap_rounds = 0, cutoffs = [], "
        "multistart_starts = 0, polish_directions = 0}}\n"
    )
    out = tmp_path / "line.nc"
    argv = ["line", str(manifest), "--out", str(out), "--f-max", str(FE_F_MAX_HZ)]
    argv += ["--cache-dir", str(cache)]
    assert main(argv) == 1  # one section failed
    with xr.open_dataset(out) as ds:
        status = dict(zip(ds.line_section.values, ds.section_status.values, strict=True))
        assert status["s1"] == status["s3"] == "finished"
        assert status["s2"].startswith("failed") and "kN" in status["s2"]
        assert set(ds.section.values) == {"s1", "s3"}
        assert ds.sizes["parameter"] == 2 * 32  # spans 3-4 droppers of the two finished sections
        assert np.all(np.isfinite(ds.error.values))  # synthetic references: errors known
        # line span = offset + section span, with one span shared by consecutive sections
        s3 = ds.where(ds.section == "s3", drop=True)
        assert set(s3.line_span.values) == {3 + 8, 4 + 8}
        # GN gives a posterior std per parameter, BO does not
        assert np.all((s3.posterior_std > 0) & (s3.posterior_std < 12.5e-3))
        assert np.isnan(ds.posterior_std.where(ds.section == "s1", drop=True).values).all()
        algorithm = dict(zip(ds.line_section.values, ds.section_algorithm.values, strict=True))
        assert algorithm == {"s1": "A4", "s2": "", "s3": "GN"}
        assert float(ds.section_chi2_per_nu.sel(line_section="s3")) > 0
        assert np.isnan(float(ds.section_best_error.sel(line_section="s3")))
    before = {
        n: (tmp_path / f"line.sections/{n}/identify.nc").stat().st_mtime for n in ("s1", "s3")
    }
    shutil.copy(good_s2, refs["s2"])  # fix the record; rerun
    assert main(argv) == 0
    after = {n: (tmp_path / f"line.sections/{n}/identify.nc").stat().st_mtime for n in ("s1", "s3")}
    assert after == before  # not run again
    with xr.open_dataset(out) as ds:
        assert list(ds.section_status.values) == ["finished"] * 3
        assert ds.sizes["parameter"] == 3 * 32


def test_a_survey_of_a_bo_section_is_a_one_line_error(tmp_path):
    from common.errors import UserError
    from problem.line.manifest import parse_line_manifest
    from problem.line.run import section_problem_spec

    for f in ("r.nc", "s.csv"):
        (tmp_path / f).write_text("x")
    m = tmp_path / "line.toml"
    m.write_text('[[section]]\nname = "a"\ncase = "ca220-small"\nrecords = "r.nc"\n'
                 'survey = "s.csv"\nalgorithm = "A4"\n')  # fmt: skip
    (section,) = parse_line_manifest(m).sections
    with pytest.raises(UserError, match=r"section 'a': survey: only algorithm GN .* not A4"):
        section_problem_spec(section)
    gn = section_problem_spec(section.__class__(**{**section.__dict__, "algorithm": "GN"}))
    assert [o["kind"] for o in gn["observations"]] == ["force", "survey"]
    assert gn["algorithm"] == "GN"
