"""The extension points stay extension points: no code outside a registry entry asks which
model variant, device or law it runs, or names one, and the package's imports form no cycle
(docs/architecture.md)."""

import ast
import re
from pathlib import Path

from cervixmj import devices, laws, variants
from cervixmj.params import PARAMS

PACKAGE = Path(__file__).resolve().parent.parent / "cervixmj"
ENTRY_FILES = {"variants.py"}  # where model names may be spelled out
#: each registry and the module it lives in (its entries' own modules may name them too)
REGISTRIES = ((variants.REGISTRY, "cervixmj.variants"), (devices.REGISTRY, "cervixmj.devices"),
              (laws.REGISTRY, "cervixmj.laws"))


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def test_no_branch_on_a_model_device_or_law_name():
    names = "|".join(re.escape(n) for n in (*variants.REGISTRY, *devices.REGISTRY, *laws.REGISTRY))
    branch = re.compile(rf"""(==|!=|\bin)\s*\(?\s*["']({names})["']|["']({names})["']\s*(==|!=)""")
    found = []
    for path in PACKAGE.rglob("*.py"):
        if path.name in ENTRY_FILES or path.parent.name in ("devices", "laws"):
            continue
        for n, line in enumerate(path.read_text().splitlines(), 1):
            if branch.search(line):  # (traction_mode once named the device; now weight or taped)
                found.append(f"{path.relative_to(PACKAGE)}:{n}: {line.strip()}")
    assert not found, "\n".join(found)


def _docstrings(tree: ast.AST) -> set[int]:
    """The ids of the docstring constants of ``tree`` (a module's, a class's, a function's)."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            first = node.body[0] if node.body else None
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                out.add(id(first.value))
    return out


def _mentions(name: str) -> re.Pattern:
    """A name inside a longer string: as a word if it has an underscore (rigid_balloon, not a
    file such as rigid_balloon.xml), quoted or after ``=`` if it is a plain word (tip, full)."""
    if "_" in name:
        return re.compile(rf"\b{re.escape(name)}\b(?!\.(xml|py|csv)\b)")
    return re.compile(rf"""(['"`]){re.escape(name)}\1|={re.escape(name)}\b""")


def test_no_plugin_name_outside_its_module_and_registry():
    """Every string of cervixmj's code (an f-string's parts included; docstrings are
    documentation) is searched for each registered name: it may appear only in the entry's
    own module and its registry's module. Elsewhere a default is the registry's constant
    (``variants.PAPER_MODEL``, ``devices.DEFAULT_DEVICE``, ``laws.PAPER_LAW``), and a question
    about an entry is one of its attributes (docs/architecture.md)."""
    homes = {name: {home, type(entry).__module__}
             for registry, home in REGISTRIES for name, entry in registry.items()}
    patterns = {name: _mentions(name) for name in homes}
    found = []
    for module, path in MODULES.items():
        tree = ast.parse(path.read_text())
        docs = _docstrings(tree)
        for node in ast.walk(tree):
            if not (isinstance(node, ast.Constant) and isinstance(node.value, str)) or id(node) in docs:
                continue
            for name, pattern in patterns.items():
                if module not in homes[name] and (node.value == name or pattern.search(node.value)):
                    found.append(f"{path.relative_to(PACKAGE.parent)}:{node.lineno}: {name!r} in "
                                 f"{node.value[:60]!r}")
    assert not found, "\n".join(found)


def _type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def imports(module: str) -> set[str]:
    """The cervixmj modules that ``module`` imports, anywhere in it (in functions too), but
    not under ``if TYPE_CHECKING:``. ``from a import b`` is an edge to ``a.b`` where that is
    a module, else to ``a``; a package that a submodule import runs first is no edge (a
    registry package importing its plug-ins, which import its base module, is no cycle)."""
    path = MODULES[module]
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _type_checking(child):
                for other in child.orelse:
                    visit(other)
                continue
            if isinstance(child, ast.Import):
                found.update(alias.name for alias in child.names)
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:
                    up = package.split(".")[: len(package.split(".")) - child.level + 1]
                    base = ".".join([*up, *([base] if base else [])])
                found.update(f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base
                             for a in child.names)
            visit(child)

    visit(ast.parse(path.read_text()))
    return {m for m in found if m in MODULES and m != module}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each as a cycle
    through them found by a walk inside the component."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    components = []

    def strong(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                components.append(set(component))

    for v in sorted(graph):
        if v not in index:
            strong(v)
    cycles = []
    for component in components:
        start = min(component)
        path, seen = [start], {start}
        while True:  # walk inside the component until a module repeats: a cycle
            nxt = min(w for w in graph[path[-1]] if w in component)
            if nxt in seen:
                cycles.append([*path[path.index(nxt):], nxt])
                break
            path.append(nxt)
            seen.add(nxt)
    return cycles


def test_no_import_cycle():
    graph = {module: imports(module) for module in MODULES}
    assert "cervixmj.devices.rigid_balloon" in graph["cervixmj.devices"]  # the walk sees imports
    assert "cervixmj.simulation" in graph["cervixmj.tissue"]
    cycles = _cycles(graph)
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def test_the_cycle_finder_finds_one():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a", "d"}, "d": set()}
    assert _cycles(graph) == [["a", "b", "c", "a"]]


def test_every_entry_declares_what_the_loop_reads():
    for v in variants.REGISTRY.values():
        assert v.xml.exists() and v.scene_xml.exists()
        assert len(v.arm_suffixes) == len(v.arm_azimuth_deg) and set(v.devices) <= set(devices.REGISTRY)
        assert v.devices and v.default_device == v.devices[0]
    for name, d in devices.REGISTRY.items():
        assert d.name == name
        assert set(d.dampings) <= set(PARAMS) and {s.name for s in d.sliders} <= set(PARAMS)
    for name, law in laws.REGISTRY.items():
        assert law.name == name


def test_defaults_live_in_their_registries():
    """The constants other modules import instead of a name: each is a registered entry."""
    assert variants.PAPER_MODEL in variants.REGISTRY and variants.WHOLE_MODEL in variants.REGISTRY
    assert {devices.DEFAULT_DEVICE, devices.BENCH_DEVICE} <= set(devices.REGISTRY)
    assert laws.PAPER_LAW in laws.REGISTRY
    assert devices.BENCH_DEVICE in variants.get(variants.WHOLE_MODEL).devices
