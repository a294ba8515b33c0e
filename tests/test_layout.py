"""The import structure of core/: every import points one way.

Read from the source (the AST), not by importing: no module of core/ may
import bpy, import inside a function (the way to dodge a cycle), import a
module above it (the floors below), or take part in an import cycle.
"""

import ast
import os

import pytest

CORE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "core")

# Floors from the bottom up: a module may import only modules of its own floor or
# of floors below it (the package's __init__ belongs to the floor of its package).
FLOORS = [
    {"core.transforms", "core.timings", "core.threads", "core.normals", "core.text", "core.primitives", "core.raster",
     "core.validate", "core.environment", "core.memory"},
    {"core.scene", "core.geometry", "core.image", "core.lighting", "core.visibility", "core.grid",
     "core.scenefile", "core.demo", "core.texture", "core.principled", "core.envmap", "core.alpha"},
    {"core.shadows"},          # the techniques and their shared machinery
    {"core.texturing", "core.shading", "core.reflections", "core.render", "core.budget"},
    {"core.compare", "core.explain"},
    {"core.cli", "core.__main__", "core"},
]


def module_name(path):
    rel = os.path.relpath(path, os.path.dirname(CORE))[:-3].replace(os.sep, ".")
    return rel[:-len(".__init__")] if rel.endswith(".__init__") else rel


def core_modules():
    out = {}
    for root, _dirs, files in os.walk(CORE):
        for f in files:
            if f.endswith(".py"):
                path = os.path.join(root, f)
                out[module_name(path)] = path
    return out


def imports(name, path):
    """(imported core module, line, at module level) for every import of the module."""
    tree = ast.parse(open(path, encoding="utf-8").read())
    package = name if path.endswith("__init__.py") else name.rpartition(".")[0]
    top = {id(node) for node in tree.body}
    top |= {id(n) for node in tree.body if isinstance(node, (ast.If, ast.Try)) for n in ast.walk(node)}
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            # "from . import x" imports x; "from .x import y" imports x (and x.y if a module)
            targets = ([] if node.level and not node.module else [target]) + \
                [f"{target}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        else:
            continue
        for t in targets:
            if t == "bpy" or t.startswith("bpy."):
                found.append(("bpy", node.lineno, id(node) in top))
            elif t == "core" or t.startswith("core."):
                found.append((t, node.lineno, id(node) in top))
    return found


def resolve(target, modules):
    """The module of ``core`` an import names (``from .x import f`` names x), or None."""
    while target and target not in modules:
        target = target.rpartition(".")[0]
    return target or None


PACKAGES = {"core.shadows", "core.explain"}
# The command line imports its commands' modules when a command runs (start-up time),
# not to dodge a cycle: it sits on the top floor, where nothing imports it.
LAZY_IMPORTS_ALLOWED = {"core.cli"}


def floor_of(name):
    for i, floor in enumerate(FLOORS):
        for f in floor:
            if name == f or (f in PACKAGES and name.startswith(f + ".")):
                return i
    raise AssertionError(f"{name}: not in any floor of tests/test_layout.py; add it where it belongs")


MODULES = core_modules()
GRAPH = {name: sorted({m for t, _, _ in imports(name, path) if t != "bpy"
                       for m in [resolve(t, MODULES)] if m is not None and m != name})
         for name, path in MODULES.items()}


@pytest.mark.parametrize("name", sorted(MODULES))
def test_imports_are_at_module_level_point_down_and_never_to_bpy(name):
    for target, line, at_top in imports(name, MODULES[name]):
        assert target != "bpy", f"{name}:{line} imports bpy"
        assert at_top or name in LAZY_IMPORTS_ALLOWED, f"{name}:{line}: import of {target} inside a function"
        mod = resolve(target, MODULES)
        if mod is not None and mod != name and not name.startswith(mod + "."):
            assert floor_of(mod) <= floor_of(name), f"{name}:{line} imports {mod}, which sits above it"


def test_there_is_no_import_cycle():
    state, stack = {}, []

    def visit(n):
        state[n] = "open"
        stack.append(n)
        for m in GRAPH[n]:
            if m.startswith(n + "."):       # a package importing its own submodules
                continue
            if state.get(m) == "open":
                cycle = stack[stack.index(m):] + [m]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if m not in state:
                visit(m)
        stack.pop()
        state[n] = "done"

    for n in sorted(GRAPH):
        if n not in state:
            visit(n)


def test_the_checks_see_an_upward_import_and_a_cycle(tmp_path):
    # The checks themselves can fail: a technique importing the renderer, and a cycle.
    (tmp_path / "bad.py").write_text("from ..render import Renderer\n\ndef f():\n    from . import other\n")
    found = imports("core.shadows.bad", str(tmp_path / "bad.py"))
    assert ("core.render", 1, True) in found and ("core.shadows.other", 4, False) in found
    assert floor_of("core.render") > floor_of("core.shadows.bad")
    global GRAPH
    saved = GRAPH
    GRAPH = {"a": ["b"], "b": ["a"]}
    try:
        with pytest.raises(AssertionError, match="import cycle: a -> b -> a"):
            test_there_is_no_import_cycle()
    finally:
        GRAPH = saved
