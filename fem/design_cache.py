"""The form-found design cached on disk, beside the modal bases (``design-<key>.npz``).

Form-finding depends only on the discretisation (case and element size), so its result is
computed once per model and read back by every later process (2 s of every ``simulate`` on
full ``ca220``). The file is keyed like the basis (sha256 of :data:`DESIGN_FORMAT` and the
model's fingerprint), written atomically (temporary file + rename) and carries a sha256 of its
arrays. A file is used only if, besides its key and checksum, the design it holds still
satisfies what form-finding solves, evaluated with this code: equilibrium to the Newton
tolerance and the design conditions to 1e-9 m (1.4 ms on ``ca220``;
:func:`fem.static.load_cached_design`). So a stale file (another
version of the residual or of the design conditions), a truncated or a corrupt one is
recomputed and replaced, never used.

Collective use (:func:`fem.static.form_find`): rank 0 reads and checks the file and broadcasts
the design, or that there is none; every rank then uses the same design or every rank joins
the form-finding. No rank opens the file on its own, so a file damaged while the ranks run
cannot make them disagree.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np

from fem.array_file import load_checked_npz, save_checked_npz

__all__ = ["DESIGN_FORMAT", "design_path", "read_design", "save_design"]

DESIGN_FORMAT = "catenary-design/1"

_FIELDS = ("dropper_length", "hinge_offset", "u", "history")


def design_key(model) -> str:
    """sha256 naming the design of ``model`` (format and the catenary's fingerprint: the
    form-finding does not depend on the pantograph or the run settings)."""
    return hashlib.sha256(f"{DESIGN_FORMAT}:{model.catenary_fingerprint()}".encode()).hexdigest()


def design_path(cache_dir: str | os.PathLike, model) -> Path:
    """Cache file of the design of ``model`` in ``cache_dir``."""
    return Path(cache_dir) / f"design-{design_key(model)[:40]}.npz"


def save_design(path: str | os.PathLike, model, design) -> Path:
    """Write ``design`` (a :class:`fem.static.Design` of ``model``) to ``path`` atomically.
    One process."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rep = design.report
    arrays = {
        "dropper_length": np.asarray(design.dropper_length, dtype=np.float64),
        "hinge_offset": np.asarray(design.hinge_offset, dtype=np.float64),
        "u": np.asarray(design.u, dtype=np.float64),
        "history": np.asarray(rep.history, dtype=np.float64),
        "report": np.array([rep.iterations, rep.residual_norm, rep.factorisations], np.float64),
    }
    return save_checked_npz(path, DESIGN_FORMAT, design_key(model), arrays, (design.provenance,))


def read_design(path: str | os.PathLike, model) -> dict:
    """The fields of the :class:`fem.static.Design` stored in ``path`` for ``model``
    (``dropper_length``, ``hinge_offset``, ``u``, ``report``, ``provenance``).

    Raises ValueError (naming the file and what failed) if it is absent or unreadable, of
    another format or model (stale), or its arrays do not match their sha256 (truncated,
    corrupt). Whether the design is still an equilibrium of this code is checked by the
    caller (:func:`fem.static.load_cached_design`).
    """
    from fem.newton import NewtonReport

    extra, arrays = load_checked_npz(path, "design", DESIGN_FORMAT, design_key(model))
    if len(extra) != 1 or any(k not in arrays for k in (*_FIELDS, "report")):
        raise ValueError(f"{path}: fields missing (corrupt)")
    if arrays["u"].shape != (model.n_dof,) or arrays["dropper_length"].shape != (
        model.mesh.n_droppers,
    ):
        raise ValueError(f"{path}: sizes do not match the model (stale)")
    n_it, rnorm, n_fact = arrays["report"]
    return {
        "dropper_length": arrays["dropper_length"],
        "hinge_offset": arrays["hinge_offset"],
        "u": arrays["u"],
        "report": NewtonReport(int(n_it), float(rnorm), tuple(arrays["history"]), int(n_fact)),
        "provenance": extra[0],
    }
