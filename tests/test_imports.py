"""The import graph of the package's modules has no cycle: every import counts, those inside
functions too (a lazy import hides a circle from Python, not from whoever edits both ends)."""

import ast
import os

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGES = ("ctsac_jax", "envs")


def modules():
    """{dotted name: path} of every module of PACKAGES (a package is its __init__)."""
    out = {}
    for pkg in PACKAGES:
        for d, _, files in os.walk(os.path.join(ROOT, pkg)):
            rel = os.path.relpath(d, ROOT).split(os.sep)
            for f in files:
                if f.endswith(".py"):
                    name = rel + ([] if f == "__init__.py" else [f[:-3]])
                    out[".".join(name)] = os.path.join(d, f)
    return out


def imports(name: str, path: str, known) -> set:
    """The modules of `known` that module `name` imports, anywhere in its source."""
    package = name if path.endswith("__init__.py") else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(open(path).read(), path)):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: from . import x, from .x import y
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(up + ([base] if base else []))
            # `from a import b`: the module a, and a.b where b is a submodule
            targets = [base] + [f"{base}.{a.name}" for a in node.names]
        else:
            continue
        for t in targets:
            if t in known and t != name:
                found.add(t)
    return found


def graph():
    known = modules()
    return {name: imports(name, path, known) for name, path in known.items()}


def find_cycle(g):
    """One cycle of the directed graph g as [a, b, ..., a], or None."""
    state, stack = {}, []

    def visit(n):
        state[n] = "open"
        stack.append(n)
        for m in sorted(g[n]):
            if state.get(m) == "open":
                return stack[stack.index(m):] + [m]
            if m not in state:
                c = visit(m)
                if c:
                    return c
        stack.pop()
        state[n] = "done"
        return None

    for n in sorted(g):
        if n not in state:
            c = visit(n)
            if c:
                return c
    return None


def test_finds_a_cycle_when_there_is_one():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None


def test_the_graph_is_read_from_the_sources(tmp_path):
    g = graph()
    assert {"ctsac_jax.rollout", "ctsac_jax.sim2sim"} <= g["ctsac_jax.evaluate"]
    assert "ctsac_jax.rollout" in g["ctsac_jax.sim2sim"]
    assert "ctsac_jax.rollout" in g["ctsac_jax.validation"]  # imported inside a method
    assert "ctsac_jax.planners.dwa" in g["ctsac_jax.planners"]  # from a package import a name
    src = tmp_path / "m.py"  # relative imports, as they would be read in ctsac_jax/planners
    src.write_text("from . import dwa\nfrom .far import FARPlanner\nfrom .. import stats\n")
    known = {"ctsac_jax.stats", "ctsac_jax.planners.dwa", "ctsac_jax.planners.far"}
    assert imports("ctsac_jax.planners.m", str(src), known) == known


def test_module_imports_have_no_cycle():
    cycle = find_cycle(graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle)
