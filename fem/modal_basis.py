"""Modal basis of the catenary linearised about a static state, with an on-disk cache.

``compute_modal_basis`` extracts the lowest modes of ``K phi = omega^2 M phi`` (SLEPc
spectrum slicing, :mod:`fem.eigensolver`) and keeps only the rows the dynamics read
(``model.dynamic_dofs()``).

Two file formats:

- the *export* file (``save_basis`` / ``load_basis``, ``catenary modes --out``): one
  self-contained netCDF-4 file, format ``catenary-modal-basis/1``, read into memory;
- the *cache* (``cache_dir``, format ``catenary-modal-basis-cache/2``): a small netCDF-4
  metadata file ``basis-v2-<fingerprint>.nc`` (frequencies, rows, the digests of the shapes)
  beside a raw ``basis-v2-<fingerprint>.shapes.npy`` that every process memory-maps, so the
  ranks of a node share one copy (:mod:`fem.array_file`, which also says how it is verified).
  Data derived once per basis (the residual flexibility) are cached beside it under the same
  fingerprint (:func:`derived_path`).

The fingerprint is the sha256 of the discretisation, the mode request and the static state.
A cache file whose fingerprint, header, size or checksum does not match (stale, truncated,
corrupt) is rebuilt, never used. A cache file of format 1 (``modes-<fingerprint>.nc``, no longer
written) where format 2 is absent stops the run with a one-line error saying to delete it so
that the basis is rebuilt. Only rank 0 writes, atomically.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass, field, is_dataclass
from pathlib import Path

import numpy as np

from fem.array_file import ArrayDigest, open_checked_npy, replace_atomically, write_checked_npy

__all__ = [
    "ModalBasis",
    "basis_fingerprint",
    "cache_path",
    "cached_rows32",
    "compute_modal_basis",
    "derived_path",
    "load_basis",
    "load_cached_basis",
    "save_basis",
    "save_cached_basis",
    "solve_count",
]

FORMAT = "catenary-modal-basis/1"  # export file; also part of the fingerprint (unchanged)
CACHE_FORMAT = "catenary-modal-basis-cache/2"
_SOLVES = 0  # number of eigen solves done by compute_modal_basis in this process


def solve_count() -> int:
    """Eigen solves done by :func:`compute_modal_basis` in this process (cache loads excluded)."""
    return _SOLVES


@dataclass(frozen=True, eq=False)
class ModalBasis:
    """Mass-normalised modes, restricted to some rows (global DOFs).

    Attributes
    ----------
    frequency_hz : (n_modes,) natural frequencies, ascending (Hz).
    dof : (n_rows,) sorted global DOF indices of the stored rows (int64).
    shapes : (n_rows, n_modes) mode shapes at those DOFs, ``Phi^T M Phi = I`` (m / sqrt(kg)).
    fingerprint : sha256 identifying model, static state and mode request.
    info : how the basis was obtained (``source`` is ``"solve"`` or ``"cache"``; solver data).
    """

    frequency_hz: np.ndarray
    dof: np.ndarray
    shapes: np.ndarray
    fingerprint: str
    info: dict = field(default_factory=dict, repr=False)

    @property
    def n_modes(self) -> int:
        return int(self.frequency_hz.shape[0])

    @property
    def nbytes(self) -> int:
        """Bytes held by the arrays."""
        return int(self.frequency_hz.nbytes + self.dof.nbytes + self.shapes.nbytes)

    def rows(self, dofs: np.ndarray) -> np.ndarray:
        """Shape rows (len(dofs), n_modes) of the given global DOFs; KeyError if not stored."""
        dofs = np.asarray(dofs, dtype=np.int64)
        pos = np.searchsorted(self.dof, dofs)
        pos_c = np.minimum(pos, max(len(self.dof) - 1, 0))
        ok = (pos < len(self.dof)) & (self.dof[pos_c] == dofs) if len(self.dof) else pos < 0
        if not np.all(ok):
            missing = dofs[~ok]
            raise KeyError(f"DOFs not stored in the modal basis: {missing[:10].tolist()}")
        return self.shapes[pos_c]

    def truncated(self, n_modes: int) -> ModalBasis:
        """The lowest ``n_modes`` modes (a view of the shapes, no copy)."""
        if not 1 <= n_modes <= self.n_modes:
            raise ValueError(f"n_modes must be in 1..{self.n_modes}, got {n_modes}")
        return ModalBasis(
            self.frequency_hz[:n_modes],
            self.dof,
            self.shapes[:, :n_modes],
            f"{self.fingerprint}:first{n_modes}",
            {**self.info, "truncated_from": self.n_modes},
        )


def _array_digest(a: np.ndarray, quantum: float | None = None) -> str:
    a = np.ascontiguousarray(a, dtype=np.float64)
    if quantum is not None:
        a = np.round(a / quantum).astype(np.int64)
    return hashlib.sha256(a.tobytes()).hexdigest()


def _checksum(freq: np.ndarray, dof: np.ndarray, shapes: np.ndarray) -> str:
    h = hashlib.sha256()
    for a in (freq, dof, shapes):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def _check_header(path, attrs: dict, fmt: str, fingerprint: str | None, checksum: str) -> None:
    """ValueError unless a basis file's attributes say ``fmt``, ``fingerprint`` (None: any)
    and ``checksum`` (of what was read)."""
    if attrs.get("format") != fmt:
        raise ValueError(f"{path}: format {attrs.get('format')!r}, expected {fmt!r}")
    if fingerprint is not None and attrs.get("fingerprint") != fingerprint:
        raise ValueError(f"{path}: stale (fingerprint {attrs.get('fingerprint')!r})")
    if attrs.get("checksum_sha256") != checksum:
        raise ValueError(f"{path}: checksum mismatch (corrupt or truncated)")


def _case_blob(model) -> str:
    if hasattr(model, "catenary_fingerprint") and callable(model.catenary_fingerprint):
        return model.catenary_fingerprint()
    case = asdict(model.case) if is_dataclass(model.case) else repr(model.case)
    return json.dumps({"case": case, "h": model.element_size}, sort_keys=True, default=str)


def basis_fingerprint(
    model, static, *, n_modes: int | None = None, f_max: float | None = None
) -> str:
    """sha256 of the discretisation (the catenary's values and the element size: not the
    pantograph nor the run settings), the request (n_modes, f_max) and the static state: its
    provenance (form-finding + exact deviations, the same on any number of ranks) when it has
    one, else u and the unstressed dropper lengths rounded to 1e-12 m."""
    blob = {
        "format": FORMAT,
        "model": _case_blob(model),
        "n_dof": int(model.n_dof),
        "n_modes": None if n_modes is None else int(n_modes),
        "f_max": None if f_max is None else float(f_max),
    }
    provenance = getattr(static, "provenance", "")
    if provenance:
        blob["static"] = provenance
    else:
        blob["u"] = _array_digest(static.u, 1e-12)
        blob["dropper_length"] = _array_digest(
            getattr(static, "dropper_length", np.zeros(0)), 1e-12
        )
    return hashlib.sha256(json.dumps(blob, sort_keys=True).encode()).hexdigest()


def cache_path(cache_dir: str | os.PathLike, fingerprint: str) -> Path:
    """Metadata file of a cached basis (format 2) in ``cache_dir``; the shapes are beside it
    (:func:`shapes_path`)."""
    return Path(cache_dir) / f"basis-v2-{fingerprint}.nc"


def shapes_path(meta_path: str | os.PathLike) -> Path:
    """Raw ``.npy`` file of the shapes belonging to the cache metadata file ``meta_path``."""
    meta_path = Path(meta_path)
    return meta_path.with_name(meta_path.name.removesuffix(".nc") + ".shapes.npy")


def _format1_cache_path(cache_dir: str | os.PathLike, fingerprint: str) -> Path:
    """Cache file of format 1 (one netCDF file), no longer written nor read."""
    return Path(cache_dir) / f"modes-{fingerprint}.nc"


def derived_path(basis: ModalBasis, tag: str) -> Path | None:
    """File for data derived from a cached ``basis`` (``tag``: kind and key), beside its
    cache files; None if the basis is not in a cache."""
    info = getattr(basis, "info", None) or {}
    meta = info.get("path")
    if not meta or info.get("format") != CACHE_FORMAT:
        return None
    meta = Path(meta)
    return meta.with_name(meta.name.removesuffix(".nc") + f".{tag}")


def cached_rows32(basis: ModalBasis, rows: np.ndarray) -> np.ndarray | None:
    """float32 copy of ``basis.shapes[rows]`` (all modes), memory-mapped from a file beside the
    cached basis and written on first use; None if the basis is not in a cache.

    The time loop reads these rows every step (``float32_rows``); as a shared file the ranks of
    a node hold one copy, and a warm start neither gathers nor converts them (4 s on ca220).
    """

    if derived_path(basis, "") is None:
        return None
    rows = np.ascontiguousarray(rows, dtype=np.int64)
    h = hashlib.sha256(rows.tobytes())
    h.update(f"{basis.fingerprint}:{basis.n_modes}".encode())  # a truncated basis differs
    path = derived_path(basis, f"rows32-{h.hexdigest()[:24]}.npy")
    meta = path.with_name(path.name + ".json")
    try:
        digest = ArrayDigest.from_json(meta.read_text())
        if digest.shape == (len(rows), basis.n_modes) and digest.dtype == "<f4":
            return open_checked_npy(path, digest)
    except (OSError, ValueError, KeyError):
        pass  # absent, stale or damaged: (re)write it
    a = np.ascontiguousarray(np.asarray(basis.shapes)[rows], dtype=np.float32)
    try:
        digest = write_checked_npy(path, a)
        replace_atomically(meta, lambda tmp: Path(tmp).write_text(digest.to_json()))
    except OSError:  # a read-only cache: a private copy
        return a
    return open_checked_npy(path, digest, verify="header")


def save_cached_basis(basis: ModalBasis, cache_dir: str | os.PathLike) -> Path:
    """Write ``basis`` to the cache (format 2): shapes ``.npy`` first, then the metadata file
    that makes it valid, each atomically. One process. Returns the metadata path."""
    import xarray as xr

    meta = cache_path(cache_dir, basis.fingerprint)
    digest = write_checked_npy(shapes_path(meta), np.asarray(basis.shapes, dtype=np.float64))
    ds = xr.Dataset(
        {
            "frequency_hz": ("mode", basis.frequency_hz, {"units": "Hz"}),
            "dof": ("row", basis.dof.astype(np.int64), {"long_name": "global DOF index"}),
        },
        attrs={
            "format": CACHE_FORMAT,
            "fingerprint": basis.fingerprint,
            "checksum_sha256": _checksum(basis.frequency_hz, basis.dof, np.zeros(0)),
            "shapes_file": shapes_path(meta).name,
            "shapes_digest": digest.to_json(),
            "shapes_units": "m kg-1/2 (translations), kg-1/2 (slopes); Phi^T M Phi = I",
        },
    )
    return replace_atomically(
        meta, lambda tmp: ds.to_netcdf(tmp, engine="netcdf4", format="NETCDF4")
    )


def load_cached_basis(
    cache_dir: str | os.PathLike, fingerprint: str, *, verify: str = "auto"
) -> ModalBasis:
    """Open a cached basis (format 2); its shapes are a read-only memory map.

    ValueError if the files are absent, stale, truncated or corrupt (``verify``: see
    :func:`fem.array_file.open_checked_npy`).
    """
    import xarray as xr

    meta = cache_path(cache_dir, fingerprint)
    try:
        with xr.open_dataset(meta, engine="netcdf4") as ds:
            attrs = dict(ds.attrs)
            freq = np.asarray(ds["frequency_hz"].values, dtype=np.float64)
            dof = np.asarray(ds["dof"].values, dtype=np.int64)
    except Exception as exc:  # HDF5/netCDF raise various types on a damaged file
        raise ValueError(f"{meta}: not a readable basis cache file ({exc})") from exc
    _check_header(meta, attrs, CACHE_FORMAT, fingerprint, _checksum(freq, dof, np.zeros(0)))
    try:
        digest = ArrayDigest.from_json(attrs["shapes_digest"])
    except (KeyError, ValueError, TypeError) as exc:
        raise ValueError(f"{meta}: shapes_digest: unreadable ({exc})") from exc
    if digest.shape != (len(dof), len(freq)):
        raise ValueError(f"{meta}: shapes {digest.shape} do not match {len(dof)} rows x "
                         f"{len(freq)} modes")  # fmt: skip
    shapes = open_checked_npy(meta.with_name(str(attrs["shapes_file"])), digest, verify=verify)
    info = {"source": "cache", "path": str(meta), "format": CACHE_FORMAT, "mmap": True}
    return ModalBasis(freq, dof, shapes, fingerprint, info)


def save_basis(basis: ModalBasis, path: str | os.PathLike) -> Path:
    """Write ``basis`` to a netCDF-4 file atomically (temporary file + rename). One process."""
    import xarray as xr

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ds = xr.Dataset(
        {
            "frequency_hz": ("mode", basis.frequency_hz, {"units": "Hz"}),
            "dof": ("row", basis.dof.astype(np.int64), {"long_name": "global DOF index"}),
            "shapes": (
                ("row", "mode"),
                basis.shapes,
                {"units": "m kg-1/2 (translations), kg-1/2 (slopes)", "normalisation": "M"},
            ),
        },
        attrs={
            "format": FORMAT,
            "fingerprint": basis.fingerprint,
            "checksum_sha256": _checksum(basis.frequency_hz, basis.dof, basis.shapes),
        },
    )
    return replace_atomically(
        path, lambda tmp: ds.to_netcdf(tmp, engine="netcdf4", format="NETCDF4")
    )


def load_basis(path: str | os.PathLike, fingerprint: str | None = None) -> ModalBasis:
    """Read a basis; ValueError if the file is not a complete, matching basis file."""
    import xarray as xr

    try:
        with xr.open_dataset(path, engine="netcdf4") as ds:
            ds.load()
            attrs = dict(ds.attrs)
            freq = np.asarray(ds["frequency_hz"].values, dtype=np.float64)
            dof = np.asarray(ds["dof"].values, dtype=np.int64)
            shapes = np.ascontiguousarray(ds["shapes"].values, dtype=np.float64)
    except Exception as exc:  # HDF5/netCDF raise various types on a damaged file
        raise ValueError(f"{path}: not a readable modal basis file ({exc})") from exc
    _check_header(path, attrs, FORMAT, fingerprint, _checksum(freq, dof, shapes))
    info = {"source": "file", "path": str(path), "format": FORMAT, "mmap": False}
    return ModalBasis(freq, dof, shapes, str(attrs["fingerprint"]), info)


def _open_cache(cache_dir, fp: str, verify: str) -> tuple[ModalBasis | None, str, str | None]:
    """The cached basis of ``fp`` and ``"ok"``, or None and why not; third, the error every
    rank raises (a format-1 file in place of format 2), else None. Rank 0 only."""
    meta = cache_path(cache_dir, fp)
    try:
        return load_cached_basis(cache_dir, fp, verify=verify), "ok", None
    except ValueError as exc:
        reason = str(exc) if meta.exists() else "absent"
    old = _format1_cache_path(cache_dir, fp)
    if reason == "absent" and old.exists():
        return None, reason, f"{old}: basis cache of format 1, no longer read: delete it to rebuild"
    return None, reason, None


def compute_modal_basis(
    model,
    static,
    comm,
    *,
    n_modes: int | None = None,
    f_max: float | None = None,
    options_prefix: str = "modes_",
    cache_dir: str | os.PathLike | None = None,
    solver_kwargs: dict | None = None,
    verify: str = "auto",
) -> ModalBasis:
    """Modal basis of ``model`` linearised about ``static`` (collective on ``comm``).

    Parameters
    ----------
    model : ``fem.model.Model``; rows kept are ``model.dynamic_dofs()``.
    static : ``fem.static.StaticState`` (``u`` in m).
    comm : MPI communicator; the eigen solve spreads frequency slices over its ranks.
    n_modes : keep the lowest ``n_modes`` modes; f_max : keep the modes below ``f_max`` Hz
        (with both, whichever is fewer).
    options_prefix : PETSc options prefix of the solver (``-modes_eps_tol`` etc.).
    cache_dir : folder of cached bases; ``None`` disables the cache.
    solver_kwargs : extra keyword arguments of :func:`fem.eigensolver.solve_gep`.
    verify : how rank 0 checks a cached basis: ``"auto"`` (full sha256 once per file
        version, then sampled blocks), ``"full"`` or ``"header"`` (:mod:`fem.array_file`).

    With ``cache_dir`` the returned shapes are a read-only memory map of the cache file
    (shared by the processes of a node); without it, an array in memory.
    """
    from fem.errors import UserError

    global _SOLVES
    if n_modes is None and f_max is None:
        raise UserError("compute_modal_basis: n_modes/f_max: give at least one")
    fp = basis_fingerprint(model, static, n_modes=n_modes, f_max=f_max)
    rank = comm.Get_rank()
    rebuild_reason = "no cache"
    if cache_dir is not None:
        opened = _open_cache(cache_dir, fp, verify) if rank == 0 else (None, None, None)
        basis = opened[0]
        status, error = comm.bcast(opened[1:], root=0)
        if error is not None:
            raise UserError(error)
        if status == "ok":
            # rank 0 verified the files; the others check header and size and map them
            if rank != 0:
                basis, status = _map_cached(cache_dir, fp)
            status = _agreed_status(comm, status)
            if status == "ok":
                return basis
            basis = None  # a rank could not open what rank 0 verified: every rank rebuilds
        rebuild_reason = status

    from fem.assembly import linearised_operators
    from fem.eigensolver import solve_gep

    K, M = linearised_operators(model, static)
    rows = np.asarray(model.dynamic_dofs(), dtype=np.int64)
    freq, shapes, info = solve_gep(
        K,
        M,
        comm,
        n_modes=n_modes,
        f_max=f_max,
        options_prefix=options_prefix,
        keep_rows=rows,
        **(solver_kwargs or {}),
    )
    _SOLVES += 1
    info["source"] = "solve"
    info["cache_status"] = rebuild_reason
    basis = ModalBasis(freq, rows, shapes, fp, info)
    if cache_dir is not None:
        if rank == 0:
            save_cached_basis(basis, cache_dir)
        comm.Barrier()
        # from now on the basis is the shared memory map of the cache, as on a warm start
        basis, status = _map_cached(cache_dir, fp)
        status = _agreed_status(comm, status)
        if status != "ok":  # on every rank alike
            raise RuntimeError(f"{status}: the basis cache changed while it was being written")
        basis.info.update(info)
    return basis


def _map_cached(cache_dir, fp: str) -> tuple[ModalBasis | None, str]:
    """The cached basis mapped after a header and size check, and "ok"; or None and why."""
    try:
        return load_cached_basis(cache_dir, fp, verify="header"), "ok"
    except ValueError as exc:
        return None, str(exc)


def _agreed_status(comm, status: str) -> str:
    """ "ok" on every rank if every rank's ``status`` is "ok", else the first rank's failure:
    the ranks act on one outcome (a file damaged while they open it cannot split them)."""
    failures = [s for s in comm.allgather(status) if s != "ok"]
    return failures[0] if failures else "ok"
