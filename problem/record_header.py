"""What a force record says of itself beyond its force trace, read from the file once.

A synthetic record (``catenary synth``) carries its raw noise std, the true parameters, its
geometry fingerprint and the modal basis it was simulated with; a measuring pantograph's record
may carry the contact-wire height under the pantograph. A measured CSV record carries none of
these: its header is empty. An unreadable netCDF file gives an empty header too (reading its
force trace names the problem).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np

from common.errors import UserError
from inverse.layout import ParameterLayout

__all__ = ["RecordHeader", "geometry_fingerprint", "read_record_header"]


def geometry_fingerprint(case_name: str, names, theta) -> str:
    """sha256 (hex) of a case name and its geometry deviations (parameter names and values, m,
    rounded to 1 nm): records of one as-built catenary share it, whatever their speed."""
    h = hashlib.sha256(str(case_name).encode())
    for n, v in zip(names, np.asarray(theta, dtype=float), strict=True):
        h.update(f"{n}={round(float(v) * 1e9)};".encode())
    return h.hexdigest()


@dataclass(frozen=True)
class RecordHeader:
    """The file's global attributes, its true parameters (m, by name) and its contact-height
    trace (positions m, heights m, std m or None when the file states none)."""

    path: str
    attrs: dict = field(default_factory=dict)
    true_parameters: dict[str, float] | None = None
    contact_height: tuple[np.ndarray, np.ndarray, float | None] | None = None

    @property
    def noise_std(self) -> float | None:
        """Raw force noise std (N) the file states (``noise_std_N`` > 0), else None."""
        v = float(self.attrs.get("noise_std_N", 0.0))
        return v if v > 0 else None

    def geometry(self) -> str | None:
        """The geometry fingerprint: the ``geometry_fingerprint`` attribute, else that of the true
        parameters (a synthetic record), else None (a measured record)."""
        if "geometry_fingerprint" in self.attrs:
            return str(self.attrs["geometry_fingerprint"])
        if self.true_parameters is None:
            return None
        names = list(self.true_parameters)
        values = [self.true_parameters[n] for n in names]
        return geometry_fingerprint(str(self.attrs.get("case", "")), names, values)

    def true_theta(self, layout: ParameterLayout) -> np.ndarray | None:
        """The true parameters on ``layout`` (m; 0 for a name the file lacks), or None."""
        if self.true_parameters is None:
            return None
        return np.array([self.true_parameters.get(n, 0.0) for n in layout.names])

    def contact_height_on(self, grid: np.ndarray) -> tuple[np.ndarray | None, float | None]:
        """The contact-height trace interpolated on ``grid`` (m) and its std (m), or (None, None);
        a trace without its std is an error."""
        if self.contact_height is None:
            return None, None
        x, h, std = self.contact_height
        if std is None:
            raise UserError(f"{self.path}: contact_height: needs a 'std' attribute (m)")
        return np.interp(grid, x, h), std


def read_record_header(path: str) -> RecordHeader:
    """The header of the record at ``path`` (empty for a CSV record or an unreadable file)."""
    path = str(path)
    if not path.endswith(".nc"):
        return RecordHeader(path)
    import xarray as xr

    try:
        with xr.open_dataset(path) as ds:
            attrs = dict(ds.attrs)
            truth = None
            if "true_parameters" in ds and "parameter" in ds:
                names = [str(n) for n in ds["parameter"].values]
                values = ds["true_parameters"].values.astype(float)
                truth = dict(zip(names, values, strict=True))
            height = None
            if "contact_height" in ds:
                da = ds["contact_height"]
                x = ds[da.dims[0]].values if da.dims[0] == "x" else ds["x"].values
                std = float(da.attrs["std"]) if "std" in da.attrs else None
                height = (np.asarray(x, dtype=float), np.asarray(da.values, dtype=float), std)
    except (OSError, ValueError):
        return RecordHeader(path)
    return RecordHeader(path, attrs, truth, height)
