"""The README's walkthrough, run as printed: its shell lines between the walkthrough markers, in
a fresh folder with a fresh basis cache, reach the report. A fast check parses each of its
``catenary`` commands with the command-line parser."""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BEGIN, END = "<!-- walkthrough:begin -->", "<!-- walkthrough:end -->"


def walkthrough_script(readme: Path = ROOT / "README.md") -> str:
    """The shell block between the README's walkthrough markers."""
    text = readme.read_text()
    assert text.count(BEGIN) == 1 and text.count(END) == 1, "one walkthrough block in README.md"
    block = text[text.index(BEGIN) + len(BEGIN) : text.index(END)].strip()
    assert block.startswith("```sh\n") and block.endswith("```"), "a ```sh block"
    return block[len("```sh\n") : -len("```")]


def commands(script: str) -> list[str]:
    """The script's commands, continuation lines joined, comments dropped."""
    joined = script.replace("\\\n", " ")
    return [c.strip() for c in joined.splitlines() if c.strip() and not c.lstrip().startswith("#")]


def test_walkthrough_commands_parse():
    from catenary.cli import build_parser

    cmds = [shlex.split(c) for c in commands(walkthrough_script()) if c.startswith("catenary ")]
    names = [c[1] for c in cmds]
    assert names == ["synth", "identify", "report"]
    for argv in cmds:
        args, rest = build_parser(argv[1]).parse_known_args(argv[1:])
        assert rest == [], f"{argv[1]}: not options of catenary: {rest}"
        assert callable(args.func)


def _shims(bin_dir: Path) -> None:
    """``catenary`` and ``python`` of this interpreter, so that the script's commands run this
    checkout's code exactly as the console script would."""
    bin_dir.mkdir()
    for name, run in (("python", ""), ("catenary", " -m catenary")):
        shim = bin_dir / name  # a script, not a symlink: a venv's python is found by its path
        shim.write_text(f'#!/bin/sh\nexec "{sys.executable}"{run} "$@"\n')
        shim.chmod(0o755)


@pytest.mark.slow
def test_walkthrough_reaches_the_report(tmp_path):
    _shims(tmp_path / "bin")
    env = dict(os.environ)
    env["PATH"] = f"{tmp_path / 'bin'}{os.pathsep}{env['PATH']}"
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    env["CATENARY_CACHE_DIR"] = str(tmp_path / "cache")  # a fresh machine's empty cache
    work = tmp_path / "work"
    work.mkdir()
    script = "set -euo pipefail\n" + walkthrough_script()
    r = subprocess.run(
        ["bash", "-c", script], cwd=work, env=env, capture_output=True, text=True, timeout=900
    )
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    lines = r.stdout.splitlines()
    head = [i for i, line in enumerate(lines) if line.startswith("walk/identify.nc: GN on")]
    assert head, r.stdout[-3000:]
    report = lines[head[-1] :]
    # the report's table: the 16 droppers of span 3, every truth compared, both data blocks
    row = next(line.split() for line in report if line.strip().startswith("L_d"))
    assert row[1] == "16"
    rms_mm, inside = float(row[2]), int(row[5].split("/")[0])
    assert rms_mm < 2.0  # the demo's settings reach the basin: 0.55 mm measured
    assert inside >= 8  # one draw: the demo's seed has 10 of 16, its errors in two weak directions
    blocks = [line for line in report if line.strip().startswith("block ")]
    assert len(blocks) == 2 and not any("MISFIT" in b for b in blocks), blocks
    png = work / "walk" / "report.png"
    assert png.stat().st_size > 10_000
    assert "wrote walk/report.png" in report
