"""The import graph of firmware_py, sim_bridge and gcs_scripts: no cycle, no arrow against the layers.

The graph is read from the sources with `ast`, not by importing them: every `import` and
`from ... import` anywhere in a module (module level, inside functions, under
`if TYPE_CHECKING:`), relative imports resolved against the module's package, `from pkg
import name` an arrow to the module pkg.name when there is one (else to pkg), and
`importlib.import_module("...")` / `__import__("...")` with a literal name. An arrow goes
to the deepest module of the three packages a name resolves to; third-party and standard
modules are left out.

The layers (docs/architecture.md):

    gcs_scripts            ground station, research tools: may import anything below
    sim_bridge/runners     closed loops without MAVLink: the autopilot's core and the plant
    sim_bridge (the rest)  the plant and its HIL side: firmware_py's shared library only
    firmware_py            the autopilot: never the plant, never the ground station;
                           its shared library (SHARED_FIRMWARE) imports only itself
"""
from __future__ import annotations

import ast
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("firmware_py", "sim_bridge", "gcs_scripts")

# What sim_bridge outside runners/ (the plant, its HIL server, the aftc-sim process) may take
# from firmware_py: code both programs need that holds none of the autopilot's logic, so the
# plant cannot learn what the controller does, and the autopilot cannot be tested against a
# plant that shares its mistakes. Never the vehicle, the node, the commander, the navigator,
# the parameters (firmware_py.parameters or firmware_py.params), nor the core's controller,
# observer, FDI or allocation. A module or a package (then everything under it).
SHARED_FIRMWARE = (
    "firmware_py.mavlink",          # the dialect, codecs, links, signing, ports, UDP helpers and
                                    #   sans-I/O protocol machines: the plant speaks MAVLink too
    "firmware_py.airframe",         # Table I: the plant's truth is read from the same files
    "firmware_py.frames",           # ENU/FLU <-> NED/FRD and home: one convention on both sides
    "firmware_py.files",            # atomic writes
    "firmware_py.realtime",         # CPU pinning, SCHED_FIFO, the ticker: both processes run real time
    "firmware_py.errors",           # UserError, the one error a user's mistake raises
    "firmware_py.startup_signals",  # SIGTERM while a process shell starts: both shells
    "firmware_py.first_period",     # the start-up benchmark's marker: both processes write it
    "firmware_py.core.jit",         # how kernels are compiled and cached: the plant's are kernels too
    "firmware_py.core.quad_model",  # the paper's model (eqs 1-6), which the ideal plant integrates
    "firmware_py.core.state",       # the names of the state vector's components: the HIL codec's,
    "firmware_py.core.reference",   #   the plant's and telemetry's layout, no logic
)
RUNNERS = "sim_bridge.runners"      # the one place in sim_bridge that flies the autopilot's core


@dataclass
class Graph:
    root: Path
    modules: dict[str, Path]                                        # module -> file
    edges: dict[str, dict[str, int]] = field(default_factory=dict)  # module -> {imported: line}

    def where(self, a: str, b: str) -> str:
        """Where a imports b: path:line of its first such import."""
        return f"{self.modules[a].relative_to(self.root)}:{self.edges[a][b]}"


def _module_name(path: Path, root: Path) -> str:
    parts = path.relative_to(root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imported_names(tree: ast.AST, module: str, is_package: bool, modules):
    """(dotted name, line) of every import in the tree, relative ones made absolute."""
    package = module if is_package else module.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                parts = parts[:len(parts) - node.level + 1]
                base = ".".join(parts + ([base] if base else []))
            for alias in node.names:
                # `from pkg import name`: the module pkg.name if it is one, else pkg itself
                name = f"{base}.{alias.name}"
                yield (name if name in modules else base), node.lineno
        elif (isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant)
              and isinstance(node.args[0].value, str)
              and (getattr(node.func, "attr", None) == "import_module"
                   or getattr(node.func, "id", None) in ("import_module", "__import__"))):
            yield node.args[0].value, node.lineno


def build_graph(root: Path = ROOT, packages=PACKAGES) -> Graph:
    """The graph of the packages under root. A package's __init__ that Python runs on the
    way to one of its modules is not an arrow (a package importing its own modules, as
    firmware_py/nav/__init__.py does, would otherwise be in a cycle with each of them)."""
    modules = {_module_name(f, root): f for p in packages for f in sorted((root / p).rglob("*.py"))}
    graph = Graph(root, modules)
    for module, path in modules.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        out: dict[str, int] = {}
        for name, line in _imported_names(tree, module, path.name == "__init__.py", modules):
            while name and name not in modules:          # a.b.Name, or a module of another package
                name = name.rpartition(".")[0]
            if name and name != module:
                out[name] = min(line, out.get(name, line))
        graph.edges[module] = out
    return graph


def strongly_connected(edges: dict[str, dict[str, int]]) -> list[list[str]]:
    """Tarjan's strongly connected components with more than one module (iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []
    for start in sorted(edges):
        if start in index:
            continue
        work = [(start, iter(sorted(edges[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            v, children = work[-1]
            for w in children:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(edges.get(w, ())))))
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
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
    return found


def shortest_cycle(edges: dict[str, dict[str, int]], component: list[str]) -> list[str]:
    """A shortest cycle of the component (the first by name of its starts among the shortest)."""
    return min((_shortest_cycle_from(edges, start, set(component)) for start in component), key=len)


def _shortest_cycle_from(edges: dict[str, dict[str, int]], start: str, inside: set[str]) -> list[str]:
    came_from: dict[str, str | None] = {start: None}
    queue = deque([start])
    while queue:
        v = queue.popleft()
        for w in sorted(edges[v]):
            if w == start:
                path = [v]
                while (previous := came_from[path[-1]]) is not None:
                    path.append(previous)
                return path[::-1] + [start]
            if w in inside and w not in came_from:
                came_from[w] = v
                queue.append(w)
    raise AssertionError(f"no cycle through {start}")


def cycle_report(graph: Graph) -> list[str]:
    lines = []
    for component in strongly_connected(graph.edges):
        cycle = shortest_cycle(graph.edges, component)
        steps = " -> ".join(f"{b} ({graph.where(a, b)})" for a, b in zip(cycle, cycle[1:]))
        lines.append(f"import cycle among {len(component)} modules {component}: {cycle[0]} -> {steps}")
    return lines


def _within(module: str, prefix: str) -> bool:
    return module == prefix or module.startswith(prefix + ".")


def layer_violation(importer: str, imported: str) -> str | None:
    """Why importer may not import imported, or None."""
    if _within(importer, "firmware_py") and (_within(imported, "sim_bridge") or _within(imported, "gcs_scripts")):
        return "the autopilot never imports the plant or the ground station"
    if _within(importer, "sim_bridge") and _within(imported, "gcs_scripts"):
        return "the plant never imports the ground station"
    if not _within(imported, "firmware_py") or _shared(imported):
        return None
    if _within(importer, "sim_bridge") and not _within(importer, RUNNERS):
        return ("outside sim_bridge/runners the plant takes from firmware_py only its shared library "
                "(SHARED_FIRMWARE in tests/unit/test_import_graph.py), never the autopilot's logic")
    if _shared(importer):
        return ("the shared library (SHARED_FIRMWARE) imports nothing else of firmware_py, so what the "
                "plant imports of it brings none of the autopilot's logic along")
    return None


def _shared(module: str) -> bool:
    return any(_within(module, shared) for shared in SHARED_FIRMWARE)


def layer_report(graph: Graph) -> list[str]:
    return [f"{graph.where(a, b)}: {a} imports {b}: {why}"
            for a in sorted(graph.edges) for b in sorted(graph.edges[a])
            if (why := layer_violation(a, b)) is not None]


# ---- the project ---------------------------------------------------------------------------

def test_the_packages_have_no_import_cycle():
    problems = cycle_report(build_graph())
    assert not problems, "\n" + "\n".join(problems)


def test_every_import_follows_the_layers():
    problems = layer_report(build_graph())
    assert not problems, "\n" + "\n".join(problems)


def test_the_graph_is_read_whole():
    """The reader sees the imports the rules are about (a reader that saw none would pass)."""
    g = build_graph()
    assert "firmware_py.vehicle" in g.edges["firmware_py.node"]                   # module level
    assert "sim_bridge.runners.offline" in g.edges["gcs_scripts.cli.main"]       # function-local
    assert "firmware_py.core.quad_model" in g.edges["sim_bridge.plant.dynamics"]
    assert all(g.edges[m] for m in ("firmware_py.autopilot", "sim_bridge.hil.sim_process",
                                    "gcs_scripts.research.reproduce"))


# ---- the reader and the rules on made-up packages -------------------------------------------

def _tree(tmp_path: Path, files: dict[str, str]) -> Graph:
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    return build_graph(tmp_path, ("pa", "pb"))


def test_every_form_of_import_is_an_arrow(tmp_path):
    g = _tree(tmp_path, {
        "pa/__init__.py": "",
        "pa/sub/__init__.py": "from . import leaf\n",
        "pa/sub/leaf.py": "from ..top import X\nfrom .. import top\n",
        "pa/top.py": "import os\nimport pa.sub.leaf as l\n",
        "pa/late.py": "def f():\n    from pa.sub import leaf\n    import importlib\n"
                      "    importlib.import_module('pb.mod')\n",
        "pa/typed.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pb.mod import Y\n",
        "pb/__init__.py": "",
        "pb/mod.py": "from pa.sub import leaf, NAME\nfrom pa import *\n",
    })
    assert g.edges["pa.sub"] == {"pa.sub.leaf": 1}
    assert g.edges["pa.sub.leaf"] == {"pa.top": 1}                        # both lines: one arrow
    assert g.edges["pa.top"] == {"pa.sub.leaf": 2}
    assert g.edges["pa.late"] == {"pa.sub.leaf": 2, "pb.mod": 4}
    assert g.edges["pa.typed"] == {"pb.mod": 3}
    assert g.edges["pb.mod"] == {"pa.sub.leaf": 1, "pa.sub": 1, "pa": 2}   # NAME is pa.sub's


def test_a_cycle_through_a_function_local_import_is_found(tmp_path):
    g = _tree(tmp_path, {
        "pa/__init__.py": "",
        "pa/a.py": "from pa import b\n",
        "pa/b.py": "from pa.c import f\n",
        "pa/c.py": "def f():\n    from .a import thing\n",
        "pb/__init__.py": "", "pb/alone.py": "import pa.a\n",
    })
    [problem] = cycle_report(g)
    assert problem == ("import cycle among 3 modules ['pa.a', 'pa.b', 'pa.c']: pa.a -> pa.b (pa/a.py:1)"
                       " -> pa.c (pa/b.py:1) -> pa.a (pa/c.py:2)")


def test_the_layer_rules():
    assert layer_violation("firmware_py.node", "sim_bridge.plant.plant")
    assert layer_violation("firmware_py.core.flight_core", "gcs_scripts.logs.metrics")
    assert layer_violation("sim_bridge.runners.offline", "gcs_scripts.logs.metrics")
    for logic in ("firmware_py.vehicle", "firmware_py.node", "firmware_py.commander", "firmware_py.nav.path",
                  "firmware_py.parameters", "firmware_py.params.table", "firmware_py.core.smc",
                  "firmware_py.core.observer", "firmware_py.core.fdi", "firmware_py.core.allocation",
                  "firmware_py.core.flight_core"):
        assert layer_violation("sim_bridge.plant.plant", logic), logic
        assert layer_violation("sim_bridge.hil.server", logic), logic
        assert layer_violation("sim_bridge.runners.offline", logic) is None
        assert layer_violation("gcs_scripts.cli.main", logic) is None
    for shared in ("firmware_py.mavlink.dialect", "firmware_py.core.quad_model", "firmware_py.errors",
                   "firmware_py.core.jit", "firmware_py.realtime"):
        assert layer_violation("sim_bridge.hil.sim_process", shared) is None
    assert layer_violation("firmware_py.core.quad_model", "firmware_py.core.jit") is None
    assert layer_violation("firmware_py.mavlink.params", "firmware_py.parameters")       # shared -> logic
    assert layer_violation("firmware_py.node", "firmware_py.vehicle") is None
    assert layer_violation("sim_bridge.plant.dynamics", "firmware_py.core.quad_modelling")
    assert layer_violation("gcs_scripts.cli.main", "sim_bridge.runners.offline") is None
