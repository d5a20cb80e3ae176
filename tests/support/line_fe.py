"""A two-section ca220-small line for the line tests: the A4 config of its sections and its
manifest (span 3's droppers of two as-built geometries, one shared span)."""

from __future__ import annotations

from pathlib import Path

# a small A4 budget per section (seconds per section)
A4_SECTION_CONFIG = (
    "seed = 0\n[bo]\nn_calls = 2\nbatch_size = 2\nn_initial_points = 2\nn_points = 100\n"
    "gp_restarts = 0\nacq_func = 'EI'\n[schedule]\nmax_inner = 1\n"
)


def two_a4_sections(ref1: Path, ref2: Path, folder: Path, line_name: str = "two-section line"):
    """``folder/line.toml`` (with its ``a4.toml``) of a two-section line (A4) on the records
    ``ref1`` (section s1) and ``ref2`` (s2), overlap one span; returns its path."""
    (folder / "a4.toml").write_text(A4_SECTION_CONFIG)
    manifest = folder / "line.toml"
    manifest.write_text(
        f'[line]\nname = "{line_name}"\noverlap_spans = 1\n'
        + "".join(
            f'[[section]]\nname = "{n}"\ncase = "ca220-small"\nrecords = ["{r}"]\n'
            'algorithm = "A4"\nconfig = "a4.toml"\n'
            for n, r in (("s1", ref1), ("s2", ref2))
        )
    )
    return manifest
