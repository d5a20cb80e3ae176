"""Record the kernel fixture ``kernel_before_split.npz`` (and a restart file) from the code as
it is; run once, at commit 23be530 (before the kernel split), from the worktree root:

    python tests/data/record_kernel_fixture.py

The runs are those of ``tests/test_kernel_equality.py``: ca220-small, 2 m mesh, the complete
dense modal basis of ``tests/test_dynamics.py``. Rerunning it after a kernel change records the
new code's values and defeats the test: don't, unless the physics changes on purpose.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent))

from tests.support.dense_small import RUNS, X_END, dense_small, run_outputs  # noqa: E402


def main() -> None:
    small = dense_small()
    commit = subprocess.run(
        ["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=HERE
    ).stdout.strip()
    arrays = {}
    for name, kw in RUNS.items():
        out = run_outputs(small, **kw)
        for k, v in out.items():
            arrays[f"{name}/{k}"] = v
        print(name, {k: v.shape for k, v in out.items()})
    np.savez_compressed(HERE / "kernel_before_split.npz", commit=np.array(commit), **arrays)
    from fem.dynamics import simulate
    from fem.run_settings import RunSettings

    run = RunSettings(x_end=X_END, float32_rows=False)
    base = simulate(small.model, small.static, small.basis, run, save_state_at=80.0)
    state = base[[v for v in base.data_vars if v.startswith("state_")]]
    state.attrs = {k: v for k, v in base.attrs.items() if k.startswith("state_")}
    enc = {v: {"zlib": True} for v in state.data_vars}
    state.to_netcdf(HERE / "restart_state_23be530.nc", encoding=enc)
    print("recorded at", commit)


if __name__ == "__main__":
    main()
