"""The GN run key sees data files by name and content, not by path: a work folder moved
elsewhere replays its journals, an edited record starts afresh."""

import shutil

from inverse.store import run_key
from problem.gn import portable_spec
from problem.spec import ForwardSpec, IdentificationSpec, Observation


def _spec(folder, cache):
    fwd = ForwardSpec("ca220-small", f_max=30.0, cache_dir=str(cache))
    obs = (Observation("force", str(folder / "ref.nc"), std=2.0),
           Observation("survey", str(folder / "survey.csv")))  # fmt: skip
    return IdentificationSpec(fwd, obs, algorithm="GN", spans=(3, 3))


def _key(spec):
    return run_key(spec=portable_spec(spec))


def test_a_moved_folder_keeps_its_key_and_an_edited_record_does_not(tmp_path):
    a = tmp_path / "a"
    a.mkdir()
    (a / "ref.nc").write_bytes(b"record bytes")
    (a / "survey.csv").write_text("x,wire,quantity,value\n")
    b = tmp_path / "moved" / "b"
    shutil.copytree(a, b)
    key = _key(_spec(a, tmp_path / "cache"))
    assert _key(_spec(b, tmp_path / "elsewhere" / "cache")) == key
    (b / "ref.nc").write_bytes(b"record bytes, edited")
    assert _key(_spec(b, tmp_path / "cache")) != key
    renamed = _spec(a, tmp_path / "cache")
    (a / "other.nc").write_bytes(b"record bytes")  # same bytes, another name: another label
    obs = (Observation("force", str(a / "other.nc"), std=2.0), renamed.observations[1])
    assert _key(IdentificationSpec(renamed.forward, obs, "GN", (3, 3))) != key
    wider = IdentificationSpec(renamed.forward, renamed.observations, "GN", (3, 4))
    assert _key(wider) != key
