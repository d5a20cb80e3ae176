"""The installed package's version, written into every result file."""

from __future__ import annotations

__all__ = ["software_version"]


def software_version() -> str:
    """The version of the installed ``catenary-inverse`` distribution, or ``0+unknown``."""
    try:
        from importlib.metadata import version

        return version("catenary-inverse")
    except Exception:  # noqa: BLE001 - not installed
        return "0+unknown"
