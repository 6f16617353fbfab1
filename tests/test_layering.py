"""Imports point one way (DESIGN §1): howtransfer is pure; schemas <- storage <- tasks <- flows."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
# package -> top-level packages of this project it must not import
FORBIDDEN = {
    "howtransfer": {"schemas", "storage", "tasks", "flows", "prefect", "prefect_dask"},
    "schemas": {"storage", "tasks", "flows", "prefect"},
    "storage": {"tasks", "flows", "prefect"},
    "tasks": {"flows"},
}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module.split(".")[0])
    return out


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_no_import_against_the_layering(package):
    bad = {str(p.relative_to(REPO)): sorted(_imports(p) & FORBIDDEN[package])
           for p in (REPO / package).rglob("*.py")}
    assert {k: v for k, v in bad.items() if v} == {}


def test_schemas_only_take_config_models_from_howtransfer():
    for p in (REPO / "schemas").rglob("*.py"):
        tree = ast.parse(p.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("howtransfer"):
                assert node.module == "howtransfer.errors" or node.module.endswith(".config"), (p, node.module)


def test_every_howtransfer_module_imports_without_pulling_in_the_pipeline():
    import subprocess
    import sys

    mods = [".".join(p.relative_to(REPO).with_suffix("").parts).removesuffix(".__init__")
            for p in sorted((REPO / "howtransfer").rglob("*.py"))]
    code = ("import importlib, sys\n"
            f"for m in {mods!r}: importlib.import_module(m)\n"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('prefect', 'schemas', 'storage', 'tasks', 'flows'))\n"
            "assert not bad, bad\n")
    res = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr[-2000:]


OURS = {"howtransfer", "schemas", "storage", "tasks", "flows", "bench", "scripts", "tests"}


def test_no_module_imports_a_private_name_of_another():
    """A name with a leading underscore is its module's own: importing it from elsewhere (code,
    bench, scripts or tests) couples the importer to internals (issue 16). Make it public, or
    move it where both can reach it (tasks/inputs.py for shared stage loaders)."""
    bad = []
    for pkg in ("howtransfer", "schemas", "storage", "tasks", "flows", "bench", "scripts", "tests"):
        for p in (REPO / pkg).rglob("*.py"):
            for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
                if isinstance(node, ast.ImportFrom) and node.module and node.level == 0 and node.module.split(".")[0] in OURS:
                    bad += [f"{p.relative_to(REPO)}: {node.module}.{a.name}" for a in node.names
                            if a.name.startswith("_") and not a.name.startswith("__")]
    assert bad == []
