"""One-way imports: the modules of ``xaer`` form layers, and a module imports only from its
own layer or below, with no import cycles.

Layers, lowest first:

0. ``xaer.rng``, ``xaer.cultures``, ``xaer.folder_io``: randomness and rulesets, no
   environment; reading and writing files of folders from anyone (no links, bounded reads).
1. ``xaer.envs`` and the ``xaer`` package itself (whose ``__init__`` imports ``xaer.envs`` to
   register the task ids).
2. ``xaer.replay``, ``xaer.agents``, ``xaer.wrappers`` and ``xaer.explainers``: replay and
   learning, and the wrappers that attach labels to other libraries' environments
   (``wrappers`` imports ``xaer.envs.labels``; ``explainers`` imports ``wrappers``).
3. ``xaer.training`` and ``xaer.integrations`` (``integrations.sb3`` builds on
   ``xaer.replay``): one run from config to checkpoints, and bridges to other libraries.
4. ``xaer.analysis``: reading runs back, the paper's score, statistics, tables and plots.
5. ``xaer.grid``: grids of runs, on local processes or Ray.
6. ``xaer.bench``: benchmarks against the peers we replace.
7. ``xaer.commands``, ``xaer.__main__``: the command line, one module per command (its parser
   and ``main``), the router, ``commands.help`` (docstrings as help, the help formatter, a
   command's parser) and ``commands.options`` (options several commands share);
   no library module imports them, and only they define a top-level ``main`` (tested).

Every import counts, at the top of a module or inside a function (imported on demand is
still a dependency), except the package's lazy exports: ``xaer.__getattr__`` hands out the
names of ``xaer.LAZY_EXPORTS`` (``xaer.load_agent``) from their modules on first use
(PEP 562), through ``importlib`` and not an import statement, so ``import xaer`` itself
imports nothing above layer 1 (tested); its imports of them under ``if TYPE_CHECKING:``,
which type them for mypy (tests/test_init.py), are not counted either. Other imports under
``if TYPE_CHECKING:`` count like any other, for the layers and for cycles: a module that
names another's types knows it, so two modules that name each other's types are one module
in two files. (Modules use them to annotate with types whose modules are costly to import,
as the log sinks name ``xaer.agents.protocol.LearnMetrics`` without importing torch.)
Importing a module runs its parent packages' ``__init__`` first; that is not counted as an
import of the parent.
"""

from __future__ import annotations

import ast
from pathlib import Path

from xaer import LAZY_EXPORTS

SRC = Path(__file__).resolve().parents[1] / "src"

LAYERS: tuple[tuple[str, ...], ...] = (
    ("xaer.rng", "xaer.cultures", "xaer.folder_io"),
    ("xaer", "xaer.envs"),
    ("xaer.replay", "xaer.agents", "xaer.wrappers", "xaer.explainers"),
    ("xaer.training", "xaer.integrations"),
    ("xaer.analysis",),
    ("xaer.grid",),
    ("xaer.bench",),
    ("xaer.commands", "xaer.__main__"),
)

def _modules() -> dict[str, tuple[Path, bool]]:
    """Dotted name -> (file, is a package ``__init__``) of every module under src/xaer."""
    modules = {}
    for path in sorted((SRC / "xaer").rglob("*.py")):
        parts = list(path.relative_to(SRC).with_suffix("").parts)
        is_package = parts[-1] == "__init__"
        if is_package:
            parts.pop()
        modules[".".join(parts)] = (path, is_package)
    return modules


MODULES = _modules()


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(tree: ast.AST, package: str) -> list[tuple[str, bool]]:
    """(imported dotted name, only under ``if TYPE_CHECKING:``) of every import in ``tree``;
    ``from a import b`` gives ``a.b`` when that is a module, else ``a``."""
    found: list[tuple[str, bool]] = []

    def visit(node: ast.AST, typing_only: bool) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for child in node.body:
                visit(child, True)
            for child in node.orelse:
                visit(child, typing_only)
            return
        if isinstance(node, ast.Import):
            found.extend((alias.name, typing_only) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            for alias in node.names:
                full = f"{name}.{alias.name}"
                found.append((full if full in MODULES else name, typing_only))
        for child in ast.iter_child_nodes(node):
            visit(child, typing_only)

    visit(tree, False)
    return found


def _owner(name: str) -> str | None:
    """The module of ``MODULES`` an imported name runs (its longest known prefix)."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _graph() -> dict[str, dict[str, bool]]:
    """importer -> {imported module: only for type checking} over xaer's own modules."""
    graph: dict[str, dict[str, bool]] = {}
    for module, (path, is_package) in MODULES.items():
        package = module if is_package else module.rpartition(".")[0]
        edges: dict[str, bool] = {}
        for name, typing_only in _imports(ast.parse(path.read_text()), package):
            if name.split(".")[0] != "xaer":
                continue
            target = _owner(name)
            if module == "xaer" and typing_only and target in LAZY_EXPORTS.values():
                continue  # the lazy exports, typed (see the docstring)
            if target is not None and target != module:
                edges[target] = edges.get(target, True) and typing_only
        graph[module] = edges
    return graph


GRAPH = _graph()


def layer_of(module: str) -> int:
    """The layer of a module: that of the longest layer entry it is, or is inside of."""
    best, best_len = -1, -1
    for level, names in enumerate(LAYERS):
        for name in names:
            inside = module == name or (name != "xaer" and module.startswith(name + "."))
            if inside and len(name) > best_len:
                best, best_len = level, len(name)
    return best


def test_the_import_graph_is_found() -> None:
    # guards the parser: a few imports that must be seen, top-level, lazy and typing-only
    assert "xaer.envs.griddrive.kernels" in GRAPH["xaer.envs.griddrive.env"]
    assert "xaer.envs.policies" in GRAPH["xaer.envs.recording"]
    assert GRAPH["xaer.training.run_logs"]["xaer.agents.protocol"] is True
    assert GRAPH["xaer.commands.grid"]["xaer.grid.ray_backend"] is False
    assert "xaer.wrappers" in GRAPH["xaer.explainers"]


def test_every_module_has_a_layer() -> None:
    missing = sorted(m for m in MODULES if layer_of(m) < 0)
    assert not missing, f"place these modules in LAYERS: {missing}"


def test_no_module_imports_from_a_higher_layer() -> None:
    upward = [
        f"{module} (layer {layer_of(module)}) imports {target} (layer {layer_of(target)})"
        for module, edges in GRAPH.items()
        for target in edges
        if layer_of(target) > layer_of(module)
    ]
    assert not upward, "\n".join(upward)


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def connect(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(edges):
        if v not in index:
            connect(v)
    return found


def test_only_commands_define_main() -> None:
    """Library modules keep functions only; a command's parser and ``main`` live in
    ``xaer.commands``."""
    with_main = sorted(
        module for module, (path, _) in MODULES.items()
        if any(isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.name == "main"
               for node in ast.parse(path.read_text()).body)
    )
    assert "xaer.commands" in with_main and "xaer.commands.train" in with_main
    outside = [m for m in with_main if m != "xaer.commands" and not m.startswith("xaer.commands.")]
    assert not outside, f"move these modules' main into xaer.commands: {outside}"


def test_no_import_cycles() -> None:
    """No cycle of any kind: imports at the top, inside functions, or for type checking."""
    edges = {module: set(targets) for module, targets in GRAPH.items()}
    assert not _cycles(edges), _cycles(edges)


def test_the_cycle_finder_finds_cycles() -> None:
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_lazy_exports_load_on_first_use_only() -> None:
    import subprocess
    import sys

    import xaer
    from xaer.training.evaluate import load_agent

    assert xaer.LAZY_EXPORTS == {"load_agent": "xaer.training.evaluate"}
    assert xaer.load_agent is load_agent
    code = ("import sys, xaer; print(any(m.startswith('xaer.training') for m in "
            "sys.modules)); xaer.load_agent; print('xaer.training.evaluate' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["False", "True"]
