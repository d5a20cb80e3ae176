"""Result files: written atomically (temp file in the same folder + rename), read with a
one-line error for a missing or unreadable file."""

from __future__ import annotations

import os
from pathlib import Path

import xarray as xr

from common.errors import UserError


def write_dataset_atomic(ds: xr.Dataset, path: str | os.PathLike) -> Path:
    """Write ``ds`` to netCDF at ``path`` so that readers never see a half-written file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        ds.to_netcdf(tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def read_dataset(path: str | os.PathLike) -> xr.Dataset:
    """The netCDF file at ``path``, loaded into memory; a missing or unreadable file is a
    UserError naming it."""
    path = Path(path)
    if not path.exists():
        raise UserError(f"{path}: file not found")
    try:
        return xr.load_dataset(path)
    except (OSError, ValueError) as e:
        raise UserError(f"{path}: cannot read as netCDF: {e}") from None
