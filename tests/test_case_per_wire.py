"""The per-wire reading of Table 2 (``ca220-per-wire``): it loads, and a reduced copy form-finds
and simulates.

The reduced copy is ``ca220-small`` (5 spans) with the ``[contact]`` table of
``ca220-per-wire``: the same wires on a section small enough for a test.
"""

from __future__ import annotations

import dataclasses
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

from fem.case import builtin_case_names, load_case

PER_WIRE = dict(EA=19.0e6, EI=279.0, mass_per_length=1.64, tension=24000.0)  # paper, Table 2
MIN_DROPPER_M = 0.15  # two clamps (~50 mm each) and some wire between them


def _text(name: str) -> str:
    return resources.files("fem.cases").joinpath(f"{name}.toml").read_text(encoding="utf-8")


def _contact_table(text: str) -> str:
    """The ``[contact]`` table of a case text (up to the next table)."""
    start = text.index("\n[contact]")
    return text[start : text.index("\n[", start + 1)]


def reduced_per_wire(tmp_path: Path) -> Path:
    """ca220-small with the contact wires of ca220-per-wire, as a case file."""
    small = _text("ca220-small")
    text = small.replace(_contact_table(small), _contact_table(_text("ca220-per-wire")))
    text = text.replace('name = "ca220-small"', 'name = "ca220-small-per-wire"')
    path = tmp_path / "ca220-small-per-wire.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_per_wire_case_is_ca220_but_for_the_contact_wires():
    assert "ca220-per-wire" in builtin_case_names()
    per_wire, pair = load_case("ca220-per-wire"), load_case("ca220")
    assert dataclasses.asdict(per_wire.contact) == PER_WIRE
    # the pair reading halves the row; everything else is the same case
    assert per_wire.contact.mass_per_length == pytest.approx(2 * pair.contact.mass_per_length)
    assert per_wire.contact.tension == pytest.approx(2 * pair.contact.tension)
    same = dataclasses.replace(per_wire, name=pair.name, source=pair.source, contact=pair.contact)
    assert same == pair


@pytest.fixture(scope="module")
def reduced(tmp_path_factory):
    from fem.model import discretize
    from fem.static import form_find, solve_static

    case = load_case(reduced_per_wire(tmp_path_factory.mktemp("per-wire")))
    model = discretize(case, 2.0)
    design = form_find(model, MPI.COMM_SELF)
    return model, design, solve_static(model, design, None, MPI.COMM_SELF)


def test_reduced_copy_loads_with_the_per_wire_contact(reduced):
    model, _, _ = reduced
    case, small = model.case, load_case("ca220-small")
    assert dataclasses.asdict(case.contact) == PER_WIRE
    assert (
        dataclasses.replace(case, name=small.name, source=small.source, contact=small.contact)
        == small
    )


def test_reduced_copy_form_finds(reduced):
    from fem.model import discretize
    from fem.static import form_find

    model, design, state = reduced
    pos = model.positions(state.u)
    heights = pos[model.mesh.steady_arms[:, 1], 2]
    assert np.max(np.abs(heights - 5.3)) < 1e-3
    assert np.all(design.dropper_length > MIN_DROPPER_M)
    assert np.all(state.dropper_tension > 0)
    # the heavier contact wires sag the messenger more: the mid-span droppers are shorter than
    # in the pair reading by about the difference of the messenger sags w L^2 / (8 T), where w
    # is the load the droppers carry: the wires' weight less what the contact wires' tension
    # holds on their presag parabola (8 T d / L^2 per wire, d = presag_ratio L)
    pair = discretize(load_case("ca220-small"), 2.0)
    pair_design = form_find(pair, MPI.COMM_SELF)
    mesh = model.mesh
    span3 = np.flatnonzero(mesh.dropper_span == 3)  # the 60 m span
    mid = span3[np.argmin(np.abs(np.asarray(mesh.dropper_x)[span3] - (95.0 + 30.0)))]
    case = model.case
    g, L, T = case.gravity, 60.0, case.messenger.tension
    d = case.layout.presag_ratio * L
    pair_contact = pair.case.contact
    extra_load = 2 * (PER_WIRE["mass_per_length"] - pair_contact.mass_per_length) * g
    extra_load -= 2 * (PER_WIRE["tension"] - pair_contact.tension) * 8 * d / L**2
    extra_sag = extra_load * L**2 / (8 * T)  # 0.32 m
    shorter = pair_design.dropper_length[mid] - design.dropper_length[mid]
    assert shorter == pytest.approx(extra_sag, rel=0.05)  # measured 0.313 m


@pytest.mark.slow
def test_reduced_copy_simulates(reduced):
    from fem.dynamics import simulate
    from fem.modal_basis import compute_modal_basis

    model, _, state = reduced
    basis = compute_modal_basis(model, state, MPI.COMM_SELF, n_modes=150)
    ds = simulate(model, state, basis)
    f = ds.contact_force_filtered.values
    assert np.all(np.isfinite(f))
    # in steady state the mean contact force is the static uplift (142 N)
    assert float(ds.mean_contact_force) == pytest.approx(142.0, abs=5.0)
    # measured 80.05 N (the pair reading of ca220-small on the same 2 m mesh and 150 modes:
    # 47.9 N); 1 % covers rounding across BLAS and eigensolver builds
    assert float(ds.std_contact_force) == pytest.approx(80.05, rel=0.01)
