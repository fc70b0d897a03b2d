"""The architecture's arrows, read from every module's imports (AST, nothing imported).

``agents -> safety_filter -> stepstone_gym``: a package may import only the packages to
its right; no library package imports ``benchmarks`` (benchmarks import the library).
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# Package -> the first-party packages it may import (besides itself).
ALLOWED = {
    "stepstone_gym": set(),
    "safety_filter": {"stepstone_gym"},
    "agents": {"safety_filter", "stepstone_gym"},
    "benchmarks": {"agents", "safety_filter", "stepstone_gym"},
}


def _imports(path: Path) -> set[str]:
    """Top-level package names imported anywhere in a module (function bodies too)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name.partition(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.partition(".")[0])
    return names


def _modules(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_imports_follow_the_arrows(package):
    modules = _modules(package)
    assert modules, f"no modules found under {package}/"
    first_party = set(ALLOWED)
    wrong = {}
    for path in modules:
        bad = (_imports(path) & first_party) - ALLOWED[package] - {package}
        if bad:
            wrong[str(path.relative_to(ROOT))] = sorted(bad)
    assert not wrong, f"imports against agents -> safety_filter -> stepstone_gym: {wrong}"


def test_the_checker_sees_a_wrong_arrow(tmp_path):
    """The AST reader catches imports at module level and inside functions."""
    module = tmp_path / "m.py"
    module.write_text("import os\nfrom safety_filter.qp import x\n\n"
                      "def f():\n    import agents.hzd\n    from . import sibling\n")
    assert _imports(module) == {"os", "safety_filter", "agents"}
