"""The core is a library: importing it loads neither ROS nor MuJoCo."""

import subprocess
import sys


def test_core_import_loads_no_rclpy_and_no_mujoco():
    code = (
        "import sys, actionground_ros.core, actionground_ros.core.descriptions.piper, "
        "actionground_ros.core.descriptions.panda\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'mujoco', 'rosidl_runtime_py'))\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"core imported {out.stdout.strip()}"


def test_demo_import_loads_no_rclpy_and_no_mujoco():
    code = ("import sys, actionground_ros.demo\n"
            "print(','.join(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'mujoco')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_the_isolation_check_can_fail():
    # Guard against a vacuous test: the same probe does see a module we import on purpose.
    code = "import sys, json\nprint('json' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "True"


# ---------------------------------------------------------------------- who imports whom
# A node may import the core, msg_adapters, sim/piper pieces and the shared node modules
# (parameters, runtime, control_loop); never another node or a runner (the harness, the demo,
# the evaluation).
_SHARED_STEMS = ("parameters", "runtime", "control_loop")
_NODE_SHARED = {f"actionground_ros.nodes.{m}" for m in _SHARED_STEMS}
_RUNNERS = ("actionground_ros.sim.harness", "actionground_ros.sim_demo", "actionground_ros.evaluation",
            "actionground_ros.libero", "actionground_ros.demo")


def _imports(path) -> set:
    """Every module a file imports, at any depth (function-level imports too), absolute."""
    import ast

    pkg = "actionground_ros.nodes"
    out = set()
    for n in ast.walk(ast.parse(path.read_text())):
        if isinstance(n, ast.Import):
            out |= {a.name for a in n.names}
        elif isinstance(n, ast.ImportFrom):
            base = n.module or ""
            if n.level:
                base = ".".join(pkg.split(".")[: len(pkg.split(".")) - n.level + 1] + ([base] if base else []))
            out.add(base)
            out |= {f"{base}.{a.name}" for a in n.names}
    return out


def _bad_imports(path) -> list:
    own = f"actionground_ros.nodes.{path.stem}"
    bad = []
    for m in sorted(_imports(path)):
        shared = any(m == s or m.startswith(s + ".") for s in _NODE_SHARED | {own})
        if m.startswith("actionground_ros.nodes.") and not shared:
            bad.append(m)
        elif m.startswith(_RUNNERS):
            bad.append(m)
    return bad


def test_no_node_imports_another_node_or_a_runner():
    from pathlib import Path

    nodes = sorted(p for p in (Path(__file__).resolve().parents[2] / "actionground_ros" / "nodes").glob("*.py")
                   if p.stem not in ("__init__", *_SHARED_STEMS))
    assert len(nodes) >= 5
    found = {p.stem: _bad_imports(p) for p in nodes}
    assert not any(found.values()), found


def test_the_import_check_can_fail(tmp_path):
    f = tmp_path / "some_node.py"
    f.write_text("def f():\n    from .mujoco_bridge import X\n    from actionground_ros.sim.harness import PHYSICS_DT\n"
                 "from .parameters import NodeParam\n")
    assert _bad_imports(f) == ["actionground_ros.nodes.mujoco_bridge", "actionground_ros.nodes.mujoco_bridge.X",
                               "actionground_ros.sim.harness", "actionground_ros.sim.harness.PHYSICS_DT"]


# ---------------------------------------------------------------------- the import graph (issue 22)
# Every import statement of a file, at any depth (a function-level import is still a dependency:
# the benchmarks' function-level imports made a cycle), resolved to the most specific module of
# the tree it names (``from pkg import name`` is pkg.name when that is a module, else pkg).
_ROOT = __import__("pathlib").Path(__file__).resolve().parents[2]
_TREES = ("actionground_ros", "msg_adapters", "benchmarks")


def _module_name(root, path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[0] == "benchmarks":
        parts = parts[1:]  # scripts, run with benchmarks/ on sys.path: `import reliability`
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def import_graph(root, trees=_TREES) -> dict:
    """``{module: {modules of the trees it imports}}`` for every .py file under ``root/<tree>``."""
    import ast

    files = {_module_name(root, p): p for t in trees for p in sorted((root / t).rglob("*.py"))}

    def resolve(name):
        while name and name not in files:
            name = name.rpartition(".")[0]
        return name or None

    graph = {}
    for mod, path in files.items():
        package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
        out = set()
        for n in ast.walk(ast.parse(path.read_text())):
            if isinstance(n, ast.Import):
                out |= {resolve(a.name) for a in n.names}
            elif isinstance(n, ast.ImportFrom):
                base = n.module or ""
                if n.level:
                    head = package.split(".")[: len(package.split(".")) - n.level + 1]
                    base = ".".join(head + ([base] if base else []))
                out |= {resolve(f"{base}.{a.name}") if f"{base}.{a.name}" in files else resolve(base)
                        for a in n.names}
        graph[mod] = out - {None, mod}
    return graph


def import_cycles(graph) -> list:
    """The strongly connected components with more than one module (Tarjan), each sorted."""
    index, low, stack, on_stack, cycles = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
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
                cycles.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return cycles


def test_no_core_module_imports_msg_adapters_or_a_node():
    graph = import_graph(_ROOT, ("actionground_ros", "msg_adapters"))
    core = {m: deps for m, deps in graph.items() if m == "actionground_ros.core" or m.startswith("actionground_ros.core.")}
    assert len(core) >= 15
    bad = {m: sorted(d for d in deps if d.startswith(("msg_adapters", "actionground_ros.nodes")))
           for m, deps in core.items()}
    assert not any(bad.values()), bad
    # (and the core imports nothing of the package outside itself: sim, piper, nodes are its users)
    outside = {m: sorted(d for d in deps if not d.startswith("actionground_ros.core")) for m, deps in core.items()}
    assert not any(outside.values()), outside


def test_the_package_imports_have_no_cycle():
    assert import_cycles(import_graph(_ROOT, ("actionground_ros", "msg_adapters"))) == []


def test_the_benchmarks_import_no_cycle_and_reach_no_module_through_sys_modules():
    """The reliability sections import the campaign's table module, never each other (they
    used to import reliability.py back through sys.modules)."""
    graph = import_graph(_ROOT)
    assert import_cycles(graph) == []
    sections = ("reliability_piper", "reliability_process")
    assert all("campaign" in graph[s] and "reliability" not in graph[s] for s in sections), \
        {s: sorted(graph[s]) for s in sections}
    assert not graph["campaign"] & {"reliability", *sections}
    sneaky = [p.name for p in (_ROOT / "benchmarks").glob("*.py")
              if "sys.modules" in p.read_text() or "__import__(" in p.read_text()]
    assert sneaky == []


def test_the_import_graph_check_can_fail(tmp_path):
    pkg = tmp_path / "actionground_ros" / "core"
    pkg.mkdir(parents=True)
    (tmp_path / "actionground_ros" / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("from .a import A\n")
    (pkg / "a.py").write_text("from .b import B\nA = 1\n")
    (pkg / "b.py").write_text("def f():\n    from actionground_ros.core import a\n    import msg_adapters.convert\nB = 2\n")
    (tmp_path / "msg_adapters").mkdir()
    (tmp_path / "msg_adapters" / "__init__.py").write_text("")
    (tmp_path / "msg_adapters" / "convert.py").write_text("")
    graph = import_graph(tmp_path, ("actionground_ros", "msg_adapters"))
    assert graph["actionground_ros.core.b"] == {"actionground_ros.core.a", "msg_adapters.convert"}
    assert import_cycles(graph) == [["actionground_ros.core.a", "actionground_ros.core.b"]]
