"""The layer contract of docs/architecture.md, read from the source (imports inside functions included).

Independent of import-linter (``[tool.importlinter]`` in pyproject.toml, run by ``.ci/run``): an AST walk
of every module of ``src/hbao_ref`` finds

(a) import circles between modules (imports inside functions count; ``if TYPE_CHECKING:`` blocks do not);
(b) private names (``_x``) imported from another module, or read off another module (``mod._x``);
    a private *module* (``from . import _validate``) may be imported: it exports plain names;
(c) modules over 600 lines;
(d) modules other than the command line (``hbao_ref.cli`` and its package) that import ``hbao_ref.cli``.

Known offenders, owned by work in progress elsewhere in the tree, are listed in ``KNOWN`` and marked
``xfail(strict=True)``: when a module is fixed, its test passes, the strict xfail fails, and the entry
must go.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parent.parent / "src"
PKG = SRC / "hbao_ref"
MAX_LINES = 600

#: (check, module) pairs that fail today and are being fixed. Remove an entry when its module passes.
KNOWN: set[tuple[str, str]] = set()


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {_module_name(p): p for p in sorted(PKG.rglob("*.py"))}
PACKAGES = {name for name, p in MODULES.items() if p.name == "__init__.py"}


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _nodes(tree: ast.AST):
    """Every node, skipping the bodies of ``if TYPE_CHECKING:``."""
    stack = [tree]
    while stack:
        node = stack.pop()
        yield node
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child.test):
                stack.extend(child.orelse)
                continue
            stack.append(child)


def _resolve(module: str, level: int, target: str | None) -> str:
    """The absolute name of ``from <level dots><target> import ...`` written in ``module``."""
    if level == 0:
        return target or ""
    base = module.split(".")
    if module not in PACKAGES:
        base = base[:-1]
    base = base[: len(base) - (level - 1)]
    return ".".join(base + ([target] if target else []))


def _owner(name: str) -> str | None:
    """The module of hbao_ref that ``name`` (a module or a name inside one) belongs to."""
    while name:
        if name in MODULES:
            return name
        name = name.rpartition(".")[0]
    return None


def _analyse(module: str):
    """(imported modules, private names taken from other modules) of ``module``."""
    tree = ast.parse(MODULES[module].read_text(encoding="utf-8"))
    imported: set[str] = set()
    private: list[str] = []
    aliases: dict[str, str] = {}  # local name -> hbao_ref module it is bound to
    for node in _nodes(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "hbao_ref":
                    target = _owner(a.name)
                    if target:
                        imported.add(target)
                        if a.asname:
                            aliases[a.asname] = target
        elif isinstance(node, ast.ImportFrom):
            source = _resolve(module, node.level, node.module)
            if source.split(".")[0] != "hbao_ref":
                continue
            for a in node.names:
                sub = f"{source}.{a.name}"
                if sub in MODULES:  # from package import module
                    imported.add(sub)
                    aliases[a.asname or a.name] = sub
                    continue
                owner = _owner(source)
                if owner is None:
                    continue
                imported.add(owner)
                if a.name.startswith("_") and not a.name.startswith("__") and owner != module:
                    private.append(f"{a.name} from {owner} (line {node.lineno})")
        elif (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in aliases
              and node.attr.startswith("_") and not node.attr.startswith("__")
              and f"{aliases[node.value.id]}.{node.attr}" not in MODULES and aliases[node.value.id] != module):
            private.append(f"{node.attr} of {aliases[node.value.id]} (line {node.lineno})")
    imported.discard(module)
    return imported, private


ANALYSIS = {m: _analyse(m) for m in MODULES}


def _graph() -> dict[str, set[str]]:
    """Module -> the hbao_ref modules it imports. Importing ``a.b`` runs ``a`` first, but a package's
    ``__init__`` importing its own submodules is not a circle with them: only the named module counts."""
    return {m: set(imp) for m, (imp, _) in ANALYSIS.items()}


def _cycles(graph):
    """The strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(comp)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def _is_cli(module: str) -> bool:
    return module in ("hbao_ref.cli", "hbao_ref.__main__") or module.startswith("hbao_ref.cli.")


def _params(check):
    return [pytest.param(m, marks=pytest.mark.xfail(strict=True, reason="known offender: see KNOWN"))
            if (check, m) in KNOWN else m for m in sorted(MODULES)]


def test_known_offenders_exist():
    gone = sorted(m for _, m in KNOWN if m not in MODULES)
    assert not gone, f"KNOWN names modules that no longer exist: {gone}; remove them"


def test_the_walk_finds_the_package():
    # The AST walk must see the modules and their imports, or every test below passes vacuously.
    assert {"hbao_ref.estimator", "hbao_ref.prepare", "hbao_ref.march", "hbao_ref.cli"} <= set(MODULES) | {
        m.rpartition(".")[0] for m in MODULES}
    assert "hbao_ref.prepare" in ANALYSIS["hbao_ref.estimator"][0]


def test_the_checks_can_fail():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [{"a", "b", "c"}]
    assert _cycles({"a": {"b"}, "b": set()}) == []
    tree = ast.parse("if TYPE_CHECKING:\n    import x\nimport y\n")
    assert [n.names[0].name for n in _nodes(tree) if isinstance(n, ast.Import)] == ["y"]
    assert _resolve("hbao_ref.io.exr", 1, "_files") == "hbao_ref.io._files"
    assert _resolve("hbao_ref.io", 1, "exr") == "hbao_ref.io.exr"
    assert _resolve("hbao_ref.ports.glsl", 2, "blur") == "hbao_ref.blur"


@pytest.mark.parametrize("module", _params("cycle"))
def test_no_import_circle(module):
    cycles = [c for c in _cycles(_graph()) if module in c]
    assert not cycles, f"{module} is in an import circle with {sorted(cycles[0] - {module})}"


@pytest.mark.parametrize("module", _params("private"))
def test_no_private_name_crosses_a_module_boundary(module):
    private = ANALYSIS[module][1]
    assert not private, f"{module} takes private names of other modules: {private}"


@pytest.mark.parametrize("module", _params("lines"))
def test_no_module_over_600_lines(module):
    n = len(MODULES[module].read_text(encoding="utf-8").splitlines())
    assert n <= MAX_LINES, f"{module} has {n} lines (at most {MAX_LINES}): split it by concern"


@pytest.mark.parametrize("module", _params("cli"))
def test_only_the_command_line_imports_the_command_line(module):
    if _is_cli(module):
        return
    bad = sorted(m for m in ANALYSIS[module][0] if _is_cli(m))
    assert not bad, f"{module} imports the command line ({bad}); the library is below it (docs/architecture.md)"
