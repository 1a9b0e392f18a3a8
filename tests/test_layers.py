"""The layout is the architecture: runtime/'s layers import only downwards, the generator and
the simulator use only the runtime's lowest layers, and no module imports itself round a cycle.

Read from the source with `ast` (every import, also the ones inside functions), so a
violation is named by file and line before anything runs.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

from tests.conftest import ROOT

PACKAGES = ("runtime", "dwd_codegen", "dwd_sim", "dwd_lab")

#: runtime's layers, lowest first: a module may import its own layer and the ones before it
LAYERS = ("core", "recording", "motors", "model", "control", "robot", "session", "operator",
          "cli")

#: what the other packages may take from the runtime. The generator also runs the control
#: layer's gains, stability analysis and step (`dwd check --rate`, `dwd bench compute`), so
#: that a module which builds is one the robot accepts at the same rate.
MAY_USE = {"dwd_codegen": {"core", "model", "motors", "control"},
           "dwd_sim": {"core", "model", "motors"},
           "dwd_lab": set(LAYERS)}

#: never imported by runtime/, at any depth (the robot computer has none of them)
FOREIGN = {"casadi", "dwd_codegen", "mujoco", "dwd_sim"}


@dataclass(frozen=True)
class Import:
    source: str  # the importing module
    target: str  # the imported module (a module of PACKAGES) or a foreign top-level name
    line: int
    nested: bool  # inside a function: imported only when that verb runs

    def where(self) -> str:
        return f"{module_files()[self.source].relative_to(ROOT)}:{self.line}"


def module_files() -> dict[str, Path]:
    found = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return found


def _resolve(name: str, modules: dict[str, Path]) -> str:
    while name and name not in modules:
        name = name.rpartition(".")[0]
    return name


def imports() -> list[Import]:
    modules = module_files()
    out = []
    for source, path in modules.items():
        tree = ast.parse(path.read_text(), str(path))
        nested_lines = {n.lineno for f in ast.walk(tree)
                        if isinstance(f, ast.FunctionDef | ast.AsyncFunctionDef)
                        for n in ast.walk(f) if isinstance(n, ast.Import | ast.ImportFrom)}
        # `if TYPE_CHECKING:` imports are for annotations only: never executed, no dependency
        typing_only = {n.lineno for f in ast.walk(tree) if isinstance(f, ast.If)
                       and isinstance(f.test, ast.Name) and f.test.id == "TYPE_CHECKING"
                       for n in ast.walk(f) if isinstance(n, ast.Import | ast.ImportFrom)}
        for node in ast.walk(tree):
            if getattr(node, "lineno", None) in typing_only:
                continue
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    here = source.split(".")
                    if path.name != "__init__.py":
                        here = here[:-1]
                    base = ".".join(here[:len(here) - node.level + 1] + ([base] if base else []))
                # `from runtime.motors import protocol`: the submodule, where it is one
                names = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base
                         for a in node.names]
            else:
                continue
            for name in names:
                target = _resolve(name, modules) or name.split(".")[0]
                if target != source:
                    out.append(Import(source, target, node.lineno, node.lineno in nested_lines))
    return out


def layer(module: str) -> str:
    """runtime.robot.safety -> robot; runtime.cli, runtime.__main__ -> cli; runtime -> core."""
    parts = module.split(".")
    if len(parts) == 1:
        return "core"
    if parts[1] in ("cli", "__main__"):
        return "cli"
    return parts[1]


def test_every_runtime_module_sits_in_a_layer():
    strays = sorted(m for m in module_files() if m.startswith("runtime")
                    and layer(m) not in LAYERS)
    assert strays == [], f"put these in one of {LAYERS} (and say where in this test)"


def test_each_runtime_layer_imports_only_itself_and_the_layers_below():
    upward = [f"{i.where()}: {layer(i.source)} imports {i.target} ({layer(i.target)})"
              for i in imports()
              if i.source.startswith("runtime") and i.target.startswith("runtime")
              and layer(i.target) in LAYERS
              and LAYERS.index(layer(i.target)) > LAYERS.index(layer(i.source))]
    assert upward == []


def test_the_experiments_are_reached_only_from_the_cli_and_only_when_a_verb_runs():
    bad = [f"{i.where()}: {i.source} imports {i.target}" for i in imports()
           if i.target.split(".")[0] == "dwd_lab" and not i.source.startswith("dwd_lab")
           and not (i.source.startswith("runtime") and layer(i.source) == "cli" and i.nested)]
    assert bad == []


def test_the_runtime_never_imports_the_generator_casadi_mujoco_or_the_simulator():
    bad = [f"{i.where()}: {i.target}" for i in imports()
           if i.source.startswith("runtime") and i.target.split(".")[0] in FOREIGN]
    assert bad == []


def test_the_generator_and_the_simulator_use_only_the_runtime_layers_they_may():
    bad = [f"{i.where()}: {i.source} imports {i.target} ({layer(i.target)})"
           for i in imports()
           if i.source.split(".")[0] in MAY_USE and i.target.startswith("runtime")
           and layer(i.target) not in MAY_USE[i.source.split(".")[0]]]
    assert bad == []


def test_no_import_cycle():
    graph: dict[str, set[str]] = {m: set() for m in module_files()}
    for i in imports():
        if i.target in graph:
            graph[i.source].add(i.target)
    cycles = _cycles(graph)
    assert cycles == [], "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return found


def test_the_cycle_finder_finds_a_cycle():
    """The check above can fail: two modules importing each other are one component."""
    assert _cycles({"a": {"b"}, "b": {"a"}, "c": {"a"}}) == [["a", "b"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_module_is_over_400_lines():
    lines = {str(p.relative_to(ROOT)): len(p.read_text().splitlines())
             for p in module_files().values()}
    long = sorted(f"{path}: {n} lines" for path, n in lines.items() if n > 400)
    assert long == [], "split these into modules with one job each"
