"""A small finite-element Gauss-Newton problem for the flow tests: ca220-small, droppers of
spans 3 and 4 (32 parameters) drawn with seed 3, its force record and a survey at masts and
mid-span (2 mm), and a GN config of one step per window (two windows, then the joint
posterior): about 1 min serial."""

from __future__ import annotations

from pathlib import Path

from tests.conftest import FE_F_MAX_HZ

# orchestration tests: the default stages (continuation, multistart,
# polish) switched off to keep them short; tests/test_identify_gn_fe.py covers the method
GN_FE_CONFIG = {
    "gn": {
        "window_size": 1, "max_iterations": 1, "max_swap_rounds": 0,
        "cutoffs": [], "multistart_starts": 0, "polish_directions": 0,
    }
}  # fmt: skip
GN_FE_STEPS = ["static-window-03", "static-window-04", "window-03", "window-04", "joint-posterior"]


def make_gn_reference(
    folder: Path, seed: int = 3, cache: Path | None = None
) -> tuple[Path, Path, Path]:
    """(basis cache, reference.nc, survey.csv) of the seeded as-built geometry in ``folder``;
    the basis cache is ``cache``, else ``folder/cache``."""
    from catenary.cli import main

    cache = folder / "cache" if cache is None else cache
    ref = folder / "reference.nc"
    argv = ["synth", "ca220-small", "--seed", str(seed), "--dropper-spans", "3:4"]
    argv += ["--survey", "masts+midspan", "--survey-std", "2e-3", "--f-max", str(FE_F_MAX_HZ)]
    argv += ["--cache-dir", str(cache), "--out", str(ref)]
    assert main(argv) == 0
    return cache, ref, folder / "reference.survey.csv"


def gn_spec(cache: Path, ref: Path, survey: Path | None, spans: tuple[int, int] = (3, 4)) -> dict:
    """The IdentificationSpec dict of the GN problem (force record and survey) on ``spans``
    (first, last): both drawn spans by default, one window per span."""
    from problem.spec import ForwardSpec, IdentificationSpec, Observation

    fwd = ForwardSpec("ca220-small", f_max=FE_F_MAX_HZ, cache_dir=str(cache))
    obs = [Observation("force", str(ref))]
    if survey is not None:
        obs.append(Observation("survey", str(survey)))
    return IdentificationSpec(fwd, tuple(obs), "GN", spans).to_dict()
