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
    module.write_text("import os\nfrom safety_filter.core.qp import x\n\n"
                      "def f():\n    import agents.hzd\n    from . import sibling\n")
    assert _imports(module) == {"os", "safety_filter", "agents"}


def _module_names(root: Path, packages) -> dict[str, Path]:
    """Dotted module name -> file, for every module of ``packages`` under ``root``."""
    names = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            names[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return names


def _run_time_nodes(tree: ast.AST):
    """The nodes that run on import or call: all but ``if TYPE_CHECKING:`` bodies."""
    stack = [tree]
    while stack:
        node = stack.pop()
        yield node
        for child in ast.iter_child_nodes(node):
            test = child.test if isinstance(child, ast.If) else None
            if isinstance(test, (ast.Name, ast.Attribute)) and "TYPE_CHECKING" in (
                    getattr(test, "id", None), getattr(test, "attr", None)):
                stack.extend(child.orelse)
            else:
                stack.append(child)


def _module_imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The project's modules that ``name`` imports, at module level or in functions.

    ``from a import b`` names module ``a.b`` when it exists, else ``a``; ``import a.b.c``
    the longest existing prefix. Imports under ``if TYPE_CHECKING:`` never run, and a
    package's ``__init__`` run before its submodule is not an edge (it is always
    imported first, whoever imports the submodule).
    """
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in _run_time_nodes(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                target = alias.name
                while target and target not in modules:
                    target = target.rpartition(".")[0]
                found.add(target)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            for alias in node.names:
                full = f"{base}.{alias.name}"
                found.add(full if full in modules else base)
    return (found & set(modules)) - {name}


def _import_cycles(root: Path, packages) -> list[list[str]]:
    """The import cycles among the modules of ``packages``: each a closed path of names."""
    modules = _module_names(root, packages)
    graph = {name: _module_imports(name, path, modules) for name, path in modules.items()}
    cycles, done = [], set()
    for start in sorted(graph):
        # Depth-first from each module, the path kept: an edge back into it is a cycle.
        path, on_path, todo = [], set(), [(start, iter(sorted(graph[start])))]
        path.append(start)
        on_path.add(start)
        while todo:
            node, edges = todo[-1]
            nxt = next(edges, None)
            if nxt is None:
                todo.pop()
                on_path.discard(path.pop())
                done.add(node)
            elif nxt in on_path:
                cycle = path[path.index(nxt):] + [nxt]
                if sorted(cycle[:-1]) not in [sorted(c[:-1]) for c in cycles]:
                    cycles.append(cycle)
            elif nxt not in done:
                path.append(nxt)
                on_path.add(nxt)
                todo.append((nxt, iter(sorted(graph[nxt]))))
    return cycles


def test_no_import_cycles():
    """No module imports itself through others, at import time or in a function."""
    cycles = _import_cycles(ROOT, sorted(ALLOWED))
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)


def test_the_cycle_finder_sees_circles(tmp_path):
    """Module-level and function-level imports close a cycle; TYPE_CHECKING ones do not."""
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from pkg.sub import b\n")
    (pkg / "sub" / "b.py").write_text("def f():\n    from ..c import g\n")
    (pkg / "c.py").write_text("import pkg.a\n")
    (pkg / "d.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                              "    from pkg import e\n")
    (pkg / "e.py").write_text("from . import d\n")
    assert _import_cycles(tmp_path, ["pkg"]) == [["pkg.a", "pkg.sub.b", "pkg.c", "pkg.a"]]
    (pkg / "c.py").write_text("import os\n")
    assert _import_cycles(tmp_path, ["pkg"]) == []


# The safety filter's rooms, and the rooms each may import (besides itself and the
# package's shared light modules, exceptions and options): core <- rabbit <- filter.
ROOMS = {
    "safety_filter.core": set(),
    "safety_filter.rabbit": {"safety_filter.core"},
    "safety_filter.filter": {"safety_filter.core", "safety_filter.rabbit"},
}
SHARED = {"safety_filter", "safety_filter.exceptions", "safety_filter.options"}


def _room(module: str) -> str | None:
    return next((room for room in ROOMS if module == room or module.startswith(room + ".")),
                None)


def test_the_safety_filter_rooms_import_one_way():
    modules = _module_names(ROOT, ["safety_filter"])
    assert {_room(m) for m in modules} >= set(ROOMS), "a room is missing"
    outside = sorted(m for m in modules if _room(m) is None and m not in SHARED)
    assert not outside, f"modules outside the rooms: {outside}"
    wrong = {}
    for name, path in modules.items():
        room = _room(name)
        if room is None:
            continue
        for target in _module_imports(name, path, modules):
            if target in SHARED or _room(target) in ROOMS[room] | {room}:
                continue
            wrong.setdefault(name, []).append(target)
    assert not wrong, f"imports against core <- rabbit <- filter: {wrong}"


def _private_imports(path: Path, modules: dict[str, Path]) -> list[str]:
    """``from m import _name`` of another project module (a name it keeps private)."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module in modules:
            found += [f"{node.module}.{a.name}" for a in node.names
                      if a.name.startswith("_") and not a.name.startswith("__")]
    return found


def test_no_module_imports_a_private_name_of_another():
    modules = _module_names(ROOT, ["stepstone_gym", "safety_filter", "agents", "benchmarks"])
    wrong = {name: found for name, path in modules.items()
             if (found := _private_imports(path, modules))}
    assert not wrong, f"private names imported across modules: {wrong}"


def test_the_private_import_check_sees_one(tmp_path):
    module = tmp_path / "m.py"
    module.write_text("from safety_filter.core.clf import _terms, RESCLF, __all__\n")
    assert _private_imports(module, {"safety_filter.core.clf": module}) == [
        "safety_filter.core.clf._terms"]


# The size rule: no function longer than this (its whole def, docstring included) ...
MAX_LINES = 80
# ... nor with more parameters than this (``self`` and ``cls`` not counted).
MAX_PARAMETERS = 12
# A compiled kernel may break the rule when a comment holding this phrase, in the
# comment lines right above its first decorator, says why it is one kernel.
KERNEL_REASON = "one compiled kernel"


def _is_njit(decorator: ast.expr) -> bool:
    """``@njit``, ``@njit(...)``, ``@numba.njit`` or ``@numba.njit(...)``."""
    target = decorator.func if isinstance(decorator, ast.Call) else decorator
    return (isinstance(target, ast.Name) and target.id == "njit") or (
        isinstance(target, ast.Attribute) and target.attr == "njit")


def _says_why_compiled(node: ast.FunctionDef, lines: list[str]) -> bool:
    """An njit kernel whose comment block right above its decorators names the reason."""
    if not any(_is_njit(d) for d in node.decorator_list):
        return False
    above = min(d.lineno for d in node.decorator_list) - 2
    while above >= 0 and lines[above].lstrip().startswith("#"):
        if KERNEL_REASON in lines[above].lower():
            return True
        above -= 1
    return False


def _is_env_constructor(node: ast.FunctionDef, parent: ast.AST | None) -> bool:
    """``__init__`` of a class that derives from ``gymnasium.Env``."""
    return (node.name == "__init__" and isinstance(parent, ast.ClassDef)
            and any(ast.unparse(base) in {"gymnasium.Env", "gym.Env", "Env"}
                    for base in parent.bases))


def _oversized(path: Path) -> list[str]:
    """The functions of a module over the size rule, each as ``name: why``.

    A compiled kernel says why it is over in a comment (:data:`KERNEL_REASON`); an
    environment's constructor is exempt from the parameter count only, since Gymnasium
    envs take their options as typed keyword arguments of ``__init__`` (as
    ``walker2d_v5`` does) and ``gymnasium.make(id, **kwargs)`` passes them there.
    """
    source = path.read_text()
    lines = source.splitlines()
    found = []
    parents = {}
    tree = ast.parse(source, filename=str(path))
    for node in ast.walk(tree):
        for child in ast.iter_child_nodes(node):
            parents[child] = node
    for node in ast.walk(tree):
        if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        if _says_why_compiled(node, lines):
            continue
        args = node.args
        names = [a.arg for a in args.posonlyargs + args.args + args.kwonlyargs]
        names += [a.arg for a in (args.vararg, args.kwarg) if a is not None]
        n_params = len([name for name in names if name not in ("self", "cls")])
        n_lines = node.end_lineno - node.lineno + 1
        why = []
        if n_lines > MAX_LINES:
            why.append(f"{n_lines} lines")
        if n_params > MAX_PARAMETERS and not _is_env_constructor(node, parents.get(node)):
            why.append(f"{n_params} parameters")
        if why:
            found.append(f"{node.name} (line {node.lineno}): {', '.join(why)}")
    return found


@pytest.mark.parametrize("package", ["stepstone_gym", "safety_filter", "agents"])
def test_no_function_is_over_the_size_rule(package):
    """No library function over 80 lines or 12 parameters, but kernels that say why.

    numba cannot take a record of arrays cheaply and a hot loop must stay in one
    compiled frame, so a kernel may be over the rule where its comment says so.
    """
    wrong = {str(path.relative_to(ROOT)): found for path in _modules(package)
             if (found := _oversized(path))}
    assert not wrong, (f"functions over {MAX_LINES} lines or {MAX_PARAMETERS} parameters "
                       f"(or kernels with no '# ... {KERNEL_REASON} ...' reason): {wrong}")


def test_the_size_check_sees_long_and_wide_functions(tmp_path):
    """Long and wide functions are caught; a kernel with its reason and an env's wide
    constructor are not; a kernel's reason must sit right above its decorator."""
    body = "    x = 1\n" * MAX_LINES
    wide = ", ".join(f"a{i}" for i in range(MAX_PARAMETERS + 1))
    module = tmp_path / "m.py"
    module.write_text(
        f"def long():\n{body}\n"
        f"def wide({wide}):\n    pass\n\n"
        f"def fits(self, {', '.join(f'a{i}' for i in range(MAX_PARAMETERS))}):\n    pass\n\n"
        f"# The hot loop is {KERNEL_REASON.title()}.\n@njit(cache=True)\n"
        f"def kernel({wide}):\n{body}\n"
        f"# {KERNEL_REASON}\n\n@numba.njit\ndef far({wide}):\n    pass\n\n"
        f"class E(gymnasium.Env):\n    def __init__(self, {wide}):\n        pass\n\n"
        f"    def step(self, {wide}):\n        pass\n")
    assert _oversized(module) == [
        f"long (line 1): {MAX_LINES + 1} lines",
        f"wide (line {MAX_LINES + 3}): {MAX_PARAMETERS + 1} parameters",
        f"far (line {2 * MAX_LINES + 16}): {MAX_PARAMETERS + 1} parameters",
        f"step (line {2 * MAX_LINES + 23}): {MAX_PARAMETERS + 1} parameters",
    ]
