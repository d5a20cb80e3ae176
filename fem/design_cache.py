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
import zipfile
from pathlib import Path

import numpy as np

from fem.array_file import arrays_sha256, save_npz_atomic

__all__ = ["DESIGN_FORMAT", "design_path", "read_design", "save_design"]

DESIGN_FORMAT = "catenary-design/1"

_FIELDS = ("dropper_length", "hinge_offset", "u", "history")


def design_key(model) -> str:
    """sha256 naming the design of ``model`` (format and the model's fingerprint)."""
    return hashlib.sha256(f"{DESIGN_FORMAT}:{model.fingerprint()}".encode()).hexdigest()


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
    meta = [DESIGN_FORMAT, design_key(model), design.provenance, arrays_sha256(arrays)]
    return save_npz_atomic(path, meta, arrays)


def read_design(path: str | os.PathLike, model) -> dict:
    """The fields of the :class:`fem.static.Design` stored in ``path`` for ``model``
    (``dropper_length``, ``hinge_offset``, ``u``, ``report``, ``provenance``).

    Raises ValueError (naming the file and what failed) if it is absent or unreadable, of
    another format or model (stale), or its arrays do not match their sha256 (truncated,
    corrupt). Whether the design is still an equilibrium of this code is checked by the
    caller (:func:`fem.static.load_cached_design`).
    """
    from fem.newton import NewtonReport

    try:
        with np.load(path, allow_pickle=False) as z:
            meta = [str(v) for v in z["meta"]]
            arrays = {k: z[k] for k in z.files if k != "meta"}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{path}: not a readable design file ({exc})") from exc
    if len(meta) != 4 or meta[0] != DESIGN_FORMAT:
        raise ValueError(f"{path}: format {meta[:1]}, expected {DESIGN_FORMAT!r}")
    if meta[1] != design_key(model):
        raise ValueError(f"{path}: stale (key {meta[1][:16]}..., another model)")
    if meta[3] != arrays_sha256(arrays) or any(k not in arrays for k in (*_FIELDS, "report")):
        raise ValueError(f"{path}: checksum mismatch (corrupt)")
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
        "provenance": meta[2],
    }
