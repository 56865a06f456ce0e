"""The packages' layering, read from their source: arrows run one way.

    analog   robot        (the floor: circuit blocks; the problem the computers solve)
      |    /   |
      |  digital          (the fixed-point twin, built on the problem)
      |  /
    system                (composes blocks, the twin's arithmetic and the problem)
    benches, examples     (on top: the public API only)

Checked statically (every ``import`` statement, at any depth, so a function-level import
cannot dodge it) and by importing each package in a fresh interpreter.
"""

import ast
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PROJECT = ("analog", "robot", "digital", "system", "benches")
ALLOWED = {
    "analog": set(),
    "robot": set(),
    "digital": {"robot"},
    "system": {"analog", "robot", "digital"},
    "benches": {"analog", "robot", "digital", "system"},
}


def _imported_packages(path):
    """Top-level project packages imported anywhere in the module at ``path``."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            found |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add(node.module.split(".")[0])
    return found & set(PROJECT)


@pytest.mark.parametrize("package", PROJECT)
def test_a_package_imports_only_the_layers_below_it(package):
    bad = {}
    for path in sorted((ROOT / package).rglob("*.py")):
        extra = _imported_packages(path) - ALLOWED[package] - {package}
        if extra:
            bad[str(path.relative_to(ROOT))] = sorted(extra)
    assert not bad, f"{package} may import only {sorted(ALLOWED[package])}; found {bad}"


@pytest.mark.parametrize("package", ["analog", "robot", "digital"])
def test_importing_a_lower_layer_loads_no_higher_one(package):
    code = (
        f"import sys, {package}; "
        "print(sorted({m.split('.')[0] for m in sys.modules} & set(%r)))" % (PROJECT,)
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    )
    loaded = set(ast.literal_eval(out.stdout.strip())) - {package}
    assert loaded <= ALLOWED[package], f"import {package} also loaded {sorted(loaded)}"


def test_benches_use_only_the_public_api():
    """A bench is what a user could write: no ``from system._x import`` of a private module."""
    bad = []
    for path in sorted((ROOT / "benches").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            for name in names:
                parts = name.split(".")
                if parts[0] in PROJECT[:4] and any(p.startswith("_") for p in parts[1:]):
                    bad.append(f"{path.name}: {name}")
    assert not bad, f"benches import private modules: {bad}"
