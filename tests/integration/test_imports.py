"""How jaxmon's modules import each other: the NumPy reference and the online monitor's log reader
import no JAX; the exports keep their names; the import graph points down (no cycle, no library
module importing the command line, no ``_private`` name imported across modules, a jaxmon import
inside a library function only with a comment saying why it is deferred); and jaxmon/__init__.py's
``TYPE_CHECKING`` block lists exactly the names ``jaxmon.__all__`` resolves lazily."""

from __future__ import annotations

import ast
import functools
import pathlib
import subprocess
import sys

import jaxmon

ROOT = pathlib.Path(jaxmon.__file__).resolve().parent  # the jaxmon package folder


def _run(code: str) -> str:
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    return p.stdout.strip()


def test_reference_and_online_monitor_import_no_jax():
    out = _run(
        "import sys, jaxmon.reference, jaxmon.reference.online, jaxmon._src.io.logs\n"
        "print('jax' in sys.modules)"
    )
    assert out == "False"


def test_exported_functions_survive_their_submodule_import():
    out = _run(
        "import types, jaxmon as jm\n"
        "from jaxmon._src.plant.simulate import closed_loop\n"
        "from jaxmon._src.monitor.tuning import TUNING_NAMES\n"
        "import jaxmon._src.analysis.margin, jaxmon._src.analysis.sweep\n"
        "import jaxmon._src.monitor.envelope\n"
        "fs = [jm.simulate, jm.tuning, jm.margin, jm.sweep, jm.envelope, jm.tune, jm.sensitivity]\n"
        "print(all(callable(f) and not isinstance(f, types.ModuleType) for f in fs))"
    )
    assert out == "True"


# ---------------------------------------------------------------------------------------------
# the import graph, read from the sources with ast (no module is imported)


def _module_name(path: pathlib.Path) -> str:
    parts = ["jaxmon", *path.relative_to(ROOT).with_suffix("").parts]
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


@functools.lru_cache(maxsize=None)
def _parse(name: str) -> tuple[ast.Module, dict, list[str]]:
    """The module's syntax tree, each node's parent and its source lines."""
    text = MODULES[name].read_text()
    tree = ast.parse(text, str(MODULES[name]))
    parents = {child: node for node in ast.walk(tree) for child in ast.iter_child_nodes(node)}
    return tree, parents, text.splitlines()


def _inside(node: ast.AST, parents: dict, test) -> bool:
    while node in parents:
        node = parents[node]
        if test(node):
            return True
    return False


def _in_function(node: ast.AST, parents: dict) -> bool:
    return _inside(node, parents, lambda n: isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)))


def _under_type_checking(node: ast.AST, parents: dict) -> bool:
    return _inside(node, parents,
                   lambda n: isinstance(n, ast.If) and "TYPE_CHECKING" in ast.unparse(n.test))


def _imports(name: str):
    """(node, imported jaxmon modules, imported names) of every import statement of ``name``.

    ``from pkg import sub`` counts as importing pkg.sub when that is a module, ``from jaxmon
    import X`` as importing the module jaxmon's lazy exports take X from.
    """
    tree, _, _ = _parse(name)
    is_pkg = MODULES[name].name == "__init__.py"
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield node, [a.name for a in node.names if a.name.split(".")[0] == "jaxmon"], []
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_pkg else name.split(".")[:-1]
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.split(".")[0] != "jaxmon":
                continue
            targets = []
            for a in node.names:
                if f"{mod}.{a.name}" in MODULES:
                    targets.append(f"{mod}.{a.name}")
                elif mod == "jaxmon" and a.name in jaxmon._EXPORTS:
                    targets.append(f"jaxmon.{jaxmon._EXPORTS[a.name]}")
                else:
                    targets.append(mod)
            yield node, targets, [a.name for a in node.names]


def _graph() -> dict[str, set[str]]:
    """module -> the jaxmon modules it imports, at the top or inside functions (what runs:
    ``if TYPE_CHECKING:`` imports left out)."""
    graph: dict[str, set[str]] = {m: set() for m in MODULES}
    for name in MODULES:
        parents = _parse(name)[1]
        for node, targets, _ in _imports(name):
            if _under_type_checking(node, parents):
                continue
            for t in targets:
                while t not in MODULES and "." in t:
                    t = t.rsplit(".", 1)[0]
                if t in MODULES and t != name:
                    graph[name].add(t)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iteratively)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    out.append(sorted(comp))
    return out


def test_cycle_finder_finds_a_cycle():
    g = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}
    assert _cycles(g) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycles_among_jaxmon_modules():
    graph = _graph()
    assert sum(len(v) for v in graph.values()) > 100  # the graph was read (not vacuous)
    cycles = _cycles(graph)
    assert not cycles, "import cycles (top-level and function-level imports): " + "; ".join(
        " <-> ".join(c) for c in cycles
    )


def _library(name: str) -> bool:
    return not name.startswith("jaxmon.cli")


def test_no_library_module_imports_the_command_line():
    bad = [
        f"{name} -> {t}"
        for name in MODULES
        if _library(name)
        for _, targets, _ in _imports(name)
        for t in targets
        if t == "jaxmon.cli" or t.startswith("jaxmon.cli.")
    ]
    assert not bad, bad


def test_no_private_name_is_imported_across_jaxmon_modules():
    bad = [
        f"{name}:{node.lineno} imports {n}"
        for name in MODULES
        for node, _, names in _imports(name)
        for n in names
        if n.startswith("_") and not n.startswith("__")
    ]
    assert not bad, bad


#: what may stand between a deferred import and its "# deferred: why" comment
ABOVE = ("import ", "from ", "#")


def test_a_deferred_library_import_says_why():
    """A jaxmon import inside a library function (not at the top of its module) has a comment
    ``# deferred: why`` among the comment / import lines right above it."""
    bad = []
    for name, path in MODULES.items():
        if not _library(name):
            continue
        _, parents, lines = _parse(name)
        for node, targets, _ in _imports(name):
            if not targets or not _in_function(node, parents):
                continue
            k = node.lineno - 2
            said = False
            while k >= 0 and (not lines[k].strip() or lines[k].lstrip().startswith(ABOVE)):
                said = said or "# deferred" in lines[k]
                k -= 1
            if not said:
                bad.append(f"{path.relative_to(ROOT.parent)}:{node.lineno}")
    assert not bad, "jaxmon imports inside functions without a '# deferred: why': " + ", ".join(bad)


def test_type_checking_block_lists_every_export():
    """Editors and type checkers see ``jm.simulate`` & co.: jaxmon/__init__.py's TYPE_CHECKING
    block imports every name of ``jaxmon.__all__`` from the module its lazy map names."""
    tree = ast.parse((ROOT / "__init__.py").read_text())
    blocks = [n for n in tree.body
              if isinstance(n, ast.If) and ast.unparse(n.test) == "TYPE_CHECKING"]
    assert len(blocks) == 1
    seen = {
        a.asname or a.name: node.module
        for node in blocks[0].body
        if isinstance(node, ast.ImportFrom)
        for a in node.names
    }
    want = {name: f"jaxmon.{mod}" for name, mod in jaxmon._EXPORTS.items()}
    assert set(jaxmon.__all__) == set(want)
    missing = sorted(set(want) - set(seen))
    extra = sorted(set(seen) - set(want))
    moved = sorted(n for n in set(want) & set(seen) if want[n] != seen[n])
    assert not (missing or extra or moved), dict(missing=missing, extra=extra, other_module=moved)


def test_every_export_resolves_from_its_module():
    out = _run(
        "import importlib, jaxmon as jm\n"
        "bad = [n for n, m in jm._EXPORTS.items()\n"
        "       if getattr(jm, n) is not getattr(importlib.import_module('jaxmon.' + m), n)]\n"
        "print(bad)"
    )
    assert out == "[]"
