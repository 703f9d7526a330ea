"""The package's structure, checked from its source with `ast` (nothing is imported).

- Data flows one way: no import cycle between modules, counting imports inside functions.
- No module imports another module's underscore name (`from m import _name`), and none
  reaches into another object's underscore attribute (`x._name`, `x` not `self`/`cls`),
  except in `vpq_jax/_internal.py`, the one documented place for such access. Private
  *module* names (`_soft/_model.py`) are fine; so are dunders and namedtuple's
  `_replace`/`_asdict`/`_fields`/`_make`.
- No function is longer than MAX_LINES lines, except numba kernels whose loops must stay
  whole to vectorise, each marked `# whole-loop kernel:` with the measured cost of
  splitting it.
- Measure names are written as a tuple, set or list of string literals, or as the keys of
  a dict literal, only in the registry (`_measures/_registry.py`): everywhere else reads
  them from there.
- Families are layers: a module imports only from its own family, from the foundation
  modules at the top level, and from families of lower layers (`LAYERS`).
- The lazy export table of `vpq_jax/__init__.py` and its `TYPE_CHECKING` imports agree.
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "vpq_jax"
INTERNAL = ROOT / "_internal.py"
REGISTRY = ROOT / "_measures" / "_registry.py"
MAX_LINES = 80
ALLOWED_ATTRS = {"_replace", "_asdict", "_fields", "_make", "_field_defaults"}
MEASURE_NAMES = {"kl", "entropy", "entropy_background", "heuristic", "vmi"}
KERNEL_MARK = "# whole-loop kernel:"
# The families from the bottom up (README, "Architecture"). `_plot` draws arrays and reads
# only the registry, so it sits low: results' `.plot()` methods call it.
LAYERS = (
    "_geometry",
    "_measures",
    "_plot",
    "_exact",
    "_soft",
    "_search",
    "_path",
    "_batch",
    "_cli",
)


def _files() -> list[Path]:
    return sorted(ROOT.rglob("*.py"))


def _module(path: Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_package(path: Path) -> bool:
    return path.name == "__init__.py"


def _resolve(path: Path, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    base = _module(path).split(".")
    if not _is_package(path):
        base = base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join([*base, *([node.module] if node.module else [])])


def _trees() -> dict[Path, ast.Module]:
    return {p: ast.parse(p.read_text(), filename=str(p)) for p in _files()}


def _graph(trees: dict[Path, ast.Module]) -> dict[str, set[str]]:
    modules = {_module(p) for p in trees}
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for path, tree in trees.items():
        here = _module(path)
        for node in ast.walk(tree):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = _resolve(path, node)
                targets = [f"{base}.{a.name}" for a in node.names] + [base]
            for t in targets:
                # `from . import _x` names a module; `from ._x import y` names the module _x
                while t and t not in modules:
                    t = t.rpartition(".")[0]
                if t and t != here and t != "vpq_jax" and not here.startswith(t + "."):
                    graph[here].add(t)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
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

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def test_no_import_cycles():
    cycles = _cycles(_graph(_trees()))
    assert not cycles, "import cycles: " + "; ".join(" <-> ".join(c) for c in cycles)


def _family(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_families_import_only_lower_layers():
    found = []
    for here, targets in _graph(_trees()).items():
        a = _family(here)
        for t in targets:
            b = _family(t)
            if a == b or b not in LAYERS or not a:  # same family, a foundation, the API
                continue
            if a not in LAYERS or LAYERS.index(b) > LAYERS.index(a):
                found.append(f"{here} imports {t}")
    assert not found, "imports against the layers:\n" + "\n".join(sorted(found))


def test_no_private_names_across_modules():
    found = []
    for path, tree in _trees().items():
        if path == INTERNAL:
            continue
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                target = _resolve(path, node)
                for a in node.names:
                    # `from . import _soft` imports a private *module*: fine
                    is_module = (ROOT.parent / target.replace(".", "/") / a.name).exists() or (
                        ROOT.parent / (target.replace(".", "/") + "/" + a.name + ".py")
                    ).exists()
                    if _private(a.name) and not is_module:
                        found.append(f"{path.relative_to(ROOT)}:{node.lineno} imports {a.name}")
            elif isinstance(node, ast.Attribute) and _private(node.attr):
                if node.attr in ALLOWED_ATTRS:
                    continue
                owner = node.value
                if isinstance(owner, ast.Name) and owner.id in ("self", "cls"):
                    continue
                if isinstance(owner, ast.Name) and _is_module_alias(tree, owner.id):
                    # `from . import _raycast` then `_raycast._Pool`: still a private name
                    pass
                found.append(f"{path.relative_to(ROOT)}:{node.lineno} reads .{node.attr}")
    assert not found, "\n".join(found)


def _is_module_alias(tree: ast.Module, name: str) -> bool:
    return any(
        isinstance(n, (ast.Import, ast.ImportFrom))
        and any((a.asname or a.name.split(".")[0]) == name for a in n.names)
        for n in ast.walk(tree)
    )


def _kernel_marked(path: Path, node: ast.AST) -> bool:
    lines = path.read_text().splitlines()
    start = min([node.lineno, *(d.lineno for d in node.decorator_list)]) - 1
    window = lines[max(0, start - 3) : node.end_lineno]
    return any(KERNEL_MARK in line for line in window)


def test_no_long_functions():
    found = []
    for path, tree in _trees().items():
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = node.end_lineno - node.lineno + 1
                if length > MAX_LINES and not _kernel_marked(path, node):
                    found.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name} {length}")
    assert not found, f"functions over {MAX_LINES} lines:\n" + "\n".join(found)


def _literal_names(node: ast.AST) -> set[str] | None:
    """The strings of a tuple, set or list of string literals, or of a dict's literal keys
    (a `MAXIMISE`-like table); None for anything else."""
    elts = node.keys if isinstance(node, ast.Dict) else getattr(node, "elts", None)
    if not isinstance(node, (ast.Tuple, ast.Set, ast.List, ast.Dict)) or len(elts) < 2:
        return None
    values = [e.value for e in elts if isinstance(e, ast.Constant)]
    if len(values) == len(elts) and all(isinstance(v, str) for v in values):
        return set(values)
    return None


def test_measure_names_only_in_registry():
    found = []
    for path, tree in _trees().items():
        if path in (REGISTRY, ROOT / "__init__.py"):  # the export table names functions
            continue
        for node in ast.walk(tree):
            names = _literal_names(node)
            if names and len(names & MEASURE_NAMES) >= 2:
                found.append(f"{path.relative_to(ROOT)}:{node.lineno} {sorted(names)}")
    assert not found, "measure names outside the registry:\n" + "\n".join(found)


def test_lazy_exports_match_type_checking_imports():
    tree = ast.parse((ROOT / "__init__.py").read_text())
    exports: dict[str, str] = {}
    typed: dict[str, str] = {}
    for node in tree.body:
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "_EXPORTS":
            pairs = zip(node.value.keys, node.value.values, strict=True)
            exports = {k.value: v.value for k, v in pairs}
        if isinstance(node, ast.If) and getattr(node.test, "id", "") == "TYPE_CHECKING":
            for imp in node.body:
                assert isinstance(imp, ast.ImportFrom)
                for a in imp.names:
                    assert a.asname == a.name, f"{a.name} is not re-exported as itself"
                    typed[a.name] = "." * (imp.level - 1) + (imp.module or "")
    assert exports, "no _EXPORTS table found"
    assert exports == typed


@pytest.mark.parametrize(
    "source, cycle",
    [
        ({"a": "from . import b", "b": "def f():\n    from . import a"}, True),
        ({"a": "from . import b", "b": "x = 1"}, False),
    ],
)
def test_cycle_finder_finds_cycles(tmp_path, source, cycle):
    """The checker itself: a cycle through an import inside a function is found."""
    graph = {"a": set(), "b": set()}
    for name, text in source.items():
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.ImportFrom):
                graph[name] |= {a.name for a in node.names}
    assert bool(_cycles(graph)) is cycle
