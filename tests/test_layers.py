"""The package layers import one way, with no cycle between modules (imports inside functions
included): fem and inverse know nothing of each other, the joining layer ``problem`` sits on
both, ``flows`` on it, the CLI ``catenary`` on top; all may import the bottom package ``common``
(errors, version, low-pass: no physics, no optimiser, no solver). Also: no Prefect or optimiser
in ``fem``, no PETSc in ``inverse``, no test code in a product package, and no physics module
reaching for ``MPI.COMM_WORLD``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("common", "fem", "inverse", "problem", "flows", "catenary")
ALLOWED = {  # package -> the project packages it may import
    "common": set(),
    "fem": {"common"},
    "inverse": {"common"},
    "problem": {"common", "fem", "inverse"},
    "flows": {"common", "fem", "inverse", "problem"},
    "catenary": {"common", "fem", "inverse", "problem", "flows"},
}
FORBIDDEN_EXTERNAL = {
    "common": {"petsc4py", "slepc4py", "mpi4py", "prefect", "skopt", "sklearn", "numba"},
    "fem": {"prefect", "skopt", "sklearn"},
    "inverse": {"petsc4py", "slepc4py", "prefect"},
    "problem": {"prefect"},
}


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            rel = f.relative_to(ROOT).with_suffix("")
            parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
            out[".".join(parts)] = f
    return out


def _imports(path: Path, module: str) -> set[str]:
    """Every module ``path`` imports, at any depth of the file (functions included)."""
    tree = ast.parse(path.read_text(), str(path))
    pkg = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                name = ".".join([*base, node.module] if node.module else base)
            else:
                name = node.module or ""
            out.add(name)
            out |= {f"{name}.{a.name}" for a in node.names}  # `from pkg import module`
    return out


MODULES = _modules()
GRAPH = {m: {i for i in _imports(f, m) if i in MODULES and i != m} for m, f in MODULES.items()}


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_run_one_way(module):
    pkg = module.split(".")[0]
    imported = _imports(MODULES[module], module)
    for name in imported:
        top = name.split(".")[0]
        if top in PACKAGES and top != pkg:
            assert top in ALLOWED[pkg], f"{module} imports {name}: {pkg} must not see {top}"
        assert top not in FORBIDDEN_EXTERNAL.get(pkg, set()), f"{module} imports {name}"
        assert top != "tests", f"{module} imports test code ({name})"


def test_no_cycle_between_modules():
    """Depth-first search of the module graph; a back edge is a cycle."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for n in sorted(GRAPH[m]):
            if state.get(n) == 1:
                cycle = stack[stack.index(n) :] + [n]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if n not in state:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in sorted(GRAPH):
        if m not in state:
            visit(m)


def test_graph_is_not_empty_and_sees_function_level_imports():
    # the checker itself: problem.setup imports fem.modal_basis inside a function
    assert "fem.modal_basis" in GRAPH["problem.setup"]
    assert len(GRAPH) > 50


@pytest.mark.parametrize("pkg", ["fem", "inverse", "problem"])
def test_no_world_communicator_in_library_code(pkg):
    """The communicator is passed in: no ``MPI.COMM_WORLD`` in the code of these packages."""
    for f in sorted((ROOT / pkg).rglob("*.py")):
        tree = ast.parse(f.read_text(), str(f))
        uses = [n.lineno for n in ast.walk(tree) if isinstance(n, ast.Attribute)
                and n.attr == "COMM_WORLD"]  # fmt: skip
        assert not uses, f"{f.relative_to(ROOT)}: MPI.COMM_WORLD at lines {uses}"


# the commands a Prefect deployment's job runs: they start Prefect, they need not import it
PREFECT_JOB_COMMANDS = {"flows.run_mpi", "flows.slurm_submit"}


def test_flows_hold_prefect_only():
    """Every module of ``flows`` imports Prefect (code without it lives in ``problem``)."""
    for module, path in MODULES.items():
        if not module.startswith("flows.") or module in PREFECT_JOB_COMMANDS:
            continue
        imported = {name.split(".")[0] for name in _imports(path, module)}
        assert "prefect" in imported, f"{module} imports no Prefect: it belongs below flows"


def test_subpackages_are_seen_and_keep_their_layer():
    # the identification's subpackages are walked like the flat modules
    assert {"inverse.gn.window", "inverse.gn.run", "inverse.bo.identify"} <= set(MODULES)
    assert "inverse.gn.state" in GRAPH["inverse.gn.window"]


@pytest.mark.parametrize("pkg", PACKAGES)
def test_no_module_above_600_lines(pkg):
    """One concept per module: a module past 600 lines holds several."""
    for f in sorted((ROOT / pkg).rglob("*.py")):
        n = len(f.read_text().splitlines())
        assert n <= 600, f"{f.relative_to(ROOT)}: {n} lines"
