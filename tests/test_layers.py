"""The layers, kept by a test: imports point one way, with no cycles, and are where a reader sees
them (at the top of the module).

The graph is built from the source (the AST), not from what an import happens to load: every
``import`` / ``from ... import`` of the project's own packages counts, at module level, under
``if TYPE_CHECKING:`` and inside functions alike (a function-level import hides an edge but is
one).  The rules (``/work/shared/design.md``, COMMON standards):

* ``experiments -> controllers -> identification -> twin``: nothing imports ``experiments``
  from below it, ``twin`` imports neither ``controllers`` nor ``identification``,
  ``identification`` does not import ``controllers`` (``models`` is data: anyone may import it,
  it imports none of the others);
* no import cycle between modules;
* function-level imports only at the command-line edge (``experiments/cli*.py``,
  ``experiments/cmd_*.py``: ``rehabtwin --help`` imports no command, a command imports what it
  runs), and elsewhere only where they defer something heavy: a third party of :data:`LAZY`
  (its import costs a process a noticeable time, measured below, or it is optional), or a
  project module whose module-level imports reach one (:func:`heavy_modules`);
* an import by name, ``importlib.import_module("a.literal")``, is an import like any other (an
  edge of the graph, in a function a function-level import).  A name computed at run time is
  not seen: the one place that does it is the command-line registry of ``experiments/cli.py``
  (``rehabtwin X`` imports ``experiments.cmd_X`` by its file name: the command-line edge, above
  every module it loads), and the registry's controller factories (``experiments.registry``
  loads ``controllers.*`` when a run asks for one: a downward edge);
* no module reads another's privates: no ``from X import _name`` of another module of the
  project's packages (``benchmarks/`` and ``scripts/`` included), no ``alias._name`` on an
  imported project module, no private attribute reached by name (``getattr(other, "_x")``) on
  another object; what another module needs is public, with a docstring
  (:func:`private_reads`).  Tests may read the privates of the code they test (a white-box
  test checks an internal table or helper directly), so ``tests/`` is outside this rule.

Each rule is also run against a small tree written here that breaks it (the checker must see
each break), so a checker that silently finds nothing fails too.
"""

from __future__ import annotations

import ast
import functools
import sys
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: The project's packages, lowest layer first (``models``: data, outside the order).
LAYERS: tuple[str, ...] = ("twin", "identification", "controllers", "experiments")
PACKAGES: tuple[str, ...] = (*LAYERS, "models")
#: Where no module may read another's privates: the packages, the benchmarks and the scripts.
PRIVATE_SCOPE: tuple[str, ...] = (*PACKAGES, "benchmarks", "scripts")

#: Third parties a function may import lazily (outside the command-line edge), with why: import
#: time measured in a process that already holds numpy (``python -c "import numpy, time; t =
#: time.perf_counter(); import X; print(time.perf_counter() - t)"``, this machine, 2 cores under
#: load), or an optional dependency.  A pool or Dask worker pays each one per process
#: (``tests/test_sweep_chunks.py``: a worker imports none of numba, scipy, matplotlib,
#: python-control, distributed before its first case).
LAZY: Mapping[str, str] = {
    "control": "python-control, 4.5 s (only the identification's own check uses it)",
    "scipy": "scipy.linalg 0.36 s, scipy.signal 1.6 s, scipy.optimize / spatial likewise",
    "numba": "0.48 s before any kernel compiles",
    "matplotlib": "0.29 s, pyplot 1.3 s (figures only)",
    "mpl_toolkits": "Matplotlib's 3-D axes (figures only)",
    "cvxpy": "2.2 s (the LMI stability checks only)",
    "distributed": "1.5 s (the Dask backend only)",
    "dask": "0.46 s (the Dask backend only)",
    "viser": "0.70 s (the viewer only)",
    "playwright": "optional (the browser tests' dev extra)",
    "imageio_ffmpeg": "optional binary lookup (video writing only)",
    "mujoco.viewer": "GLFW window (the native viewer only)",
}


def _is_edge(module: str) -> bool:
    """The command-line edge: ``experiments.cli*`` and ``experiments.cmd_*`` modules."""
    parts = module.split(".")
    return len(parts) == 2 and parts[0] == "experiments" and parts[1].startswith(("cli", "cmd_"))


@dataclass(frozen=True)
class Import:
    """One import statement's target: the importing module, the imported module, where."""

    source: str
    target: str
    line: int
    in_function: bool
    type_checking: bool


def modules_of(root: Path, packages: Iterable[str] = PACKAGES) -> dict[str, Path]:
    """Dotted module name -> file, for every ``.py`` under the packages."""
    out = {}
    for pkg in packages:
        for path in sorted((root / pkg).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


def _resolve(module: str, is_package: bool, node: ast.ImportFrom) -> str:
    """The absolute module a ``from`` import names (relative levels resolved)."""
    if not node.level:
        return node.module or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join([*base, *([node.module] if node.module else [])])


@functools.cache
def _parse(path: Path) -> ast.Module:
    """The module's syntax tree (parsed once per test session: every checker reads it)."""
    return ast.parse(path.read_text(encoding="utf-8"), str(path))


def _imported_by_name(node: ast.AST) -> str | None:
    """The module an ``importlib.import_module("literal")`` (``import_module("literal")``,
    ``__import__("literal")``) call names, else None (a name computed at run time is not seen:
    module docstring)."""
    if not isinstance(node, ast.Call) or not node.args:
        return None
    func = ast.unparse(node.func)
    arg = node.args[0]
    by_name = ("importlib.import_module", "import_module", "__import__")
    if func in by_name and isinstance(arg, ast.Constant):
        return arg.value if isinstance(arg.value, str) else None
    return None


def imports_of(module: str, path: Path) -> list[Import]:
    """Every import statement of one module, each target as a dotted name (a ``from X import
    y`` counts as ``X.y`` when that is a module of the tree, else ``X``; see :func:`graph`)."""
    tree = _parse(path)
    found: list[Import] = []

    def visit(node: ast.AST, in_function: bool, type_checking: bool) -> None:
        for child in ast.iter_child_nodes(node):
            func = in_function or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef)
            tc = type_checking or (
                isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test)
            )
            if isinstance(child, ast.Import):
                for alias in child.names:
                    found.append(Import(module, alias.name, child.lineno, func, tc))
            elif isinstance(child, ast.ImportFrom):
                base = _resolve(module, path.name == "__init__.py", child)
                for alias in child.names:
                    found.append(Import(module, f"{base}.{alias.name}", child.lineno, func, tc))
            elif (name := _imported_by_name(child)) is not None:
                found.append(Import(module, name, child.lineno, func, tc))
            visit(child, func, tc)

    visit(tree, False, False)
    return found


def graph(root: Path, packages: Iterable[str] = PACKAGES) -> tuple[dict[str, set[str]], list]:
    """``(edges, imports)``: module -> the project modules it imports (every kind of import),
    and every import statement (third parties too)."""
    mods = modules_of(root, packages)
    edges: dict[str, set[str]] = {m: set() for m in mods}
    every: list[Import] = []
    for m, path in mods.items():
        for imp in imports_of(m, path):
            target = imp.target
            while target and target not in mods:  # X.name -> X when name is not a module
                target = target.rpartition(".")[0]
            every.append(
                Import(m, target or imp.target, imp.line, imp.in_function, imp.type_checking)
            )
            if target and target != m:
                edges[m].add(target)
    return edges, every


def layer_violations(edges: Mapping[str, set[str]]) -> list[str]:
    """Imports against the layer order (``experiments -> controllers -> identification ->
    twin``; ``models`` imports none of them)."""
    rank = {pkg: i for i, pkg in enumerate(LAYERS)}
    bad = []
    for m, targets in sorted(edges.items()):
        here = m.split(".")[0]
        for t in sorted(targets):
            there = t.split(".")[0]
            if here == "models" and there != "models":
                bad.append(f"{m} -> {t} (models is data: it imports none of the layers)")
            elif there in rank and here in rank and rank[there] > rank[here]:
                bad.append(f"{m} -> {t} ({here} is below {there})")
    return bad


def cycles(edges: Mapping[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []
    counter = [0]
    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10 * len(edges) + 100))

    def strong(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                strong(w)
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
                found.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            strong(v)
    return found


def _lazy(target: str) -> bool:
    return any(target == k or target.startswith(k + ".") for k in LAZY)


def heavy_modules(imports: Iterable[Import]) -> set[str]:
    """Project modules whose import (module-level imports, followed through the project's
    modules) imports a third party of :data:`LAZY`."""
    eager: dict[str, set[str]] = {}
    for imp in imports:
        if not imp.in_function and not imp.type_checking:
            eager.setdefault(imp.source, set()).add(imp.target)
    heavy = {m for m, targets in eager.items() if any(_lazy(t) for t in targets)}
    grew = True
    while grew:
        more = {m for m, targets in eager.items() if m not in heavy and targets & heavy}
        heavy |= more
        grew = bool(more)
    return heavy


def hidden_imports(imports: Iterable[Import]) -> list[str]:
    """Function-level imports away from the command-line edge that defer nothing heavy (neither
    a third party of :data:`LAZY` nor a project module of :func:`heavy_modules`)."""
    imports = list(imports)
    heavy = heavy_modules(imports)
    bad = []
    for imp in imports:
        if not imp.in_function or _is_edge(imp.source):
            continue
        if _lazy(imp.target) or imp.target in heavy:
            continue
        bad.append(f"{imp.source}:{imp.line} imports {imp.target} inside a function")
    return bad


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def private_reads(root: Path, packages: Iterable[str] = PRIVATE_SCOPE) -> list[str]:
    """Reads of another module's privates: ``from X import _name`` where ``X`` is another
    module of the tree (absolute or relative), and ``alias._name`` where ``alias`` is a project
    module this module imports (``import a.b as alias``, ``from a import b``, ``import a.b``
    read as ``a.b._name``) or on a class or function imported from another module
    (``from a.b import Plant``, ``Plant._name``), and a private attribute reached by name on an
    object other than ``self`` / ``cls`` (``getattr(loop, "_x")``, ``other.__dict__["_x"]``: state
    put on an object of another class).  Plain attribute reads on objects (``other._x``) are not
    judged here: which class an object is of is not in the syntax."""
    packages = tuple(packages)
    mods = modules_of(root, packages)
    bad = []
    for m, path in mods.items():
        nodes = list(ast.walk(_parse(path)))  # walked once, read three times
        aliases: dict[str, str] = {}  # a name bound to a project module -> that module
        for node in nodes:
            if isinstance(node, ast.ImportFrom):
                base = _resolve(m, path.name == "__init__.py", node)
                if base.split(".")[0] not in packages:
                    continue
                for a in node.names:
                    if f"{base}.{a.name}" in mods:
                        aliases[a.asname or a.name] = f"{base}.{a.name}"
                    elif _private(a.name) and base != m:
                        bad.append(f"{m}:{node.lineno} imports {a.name} from {base}")
                    elif base != m:  # a class or function of another module: Name._x
                        aliases[a.asname or a.name] = f"{base}.{a.name}"
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.split(".")[0] in packages:
                        aliases[a.asname or a.name] = a.name
        imported_roots = {v.split(".")[0] for k, v in aliases.items() if k == v.split(".")[0]}
        for node in nodes:
            if not (isinstance(node, ast.Attribute) and _private(node.attr)):
                continue
            dotted = ast.unparse(node.value)
            target = aliases.get(dotted)
            if target is None and dotted in mods and dotted.split(".")[0] in imported_roots:
                target = dotted  # import a.b, read as a.b._name
            if target is not None and target != m:
                bad.append(f"{m}:{node.lineno} reads {target}.{node.attr}")
        for node in nodes:
            name = _private_by_name(node)
            if name is not None:
                bad.append(f"{m}:{node.lineno} reaches {name} by name")
    return sorted(set(bad))


#: Built-ins that reach an attribute by a name given as a string.
_BY_NAME = ("getattr", "setattr", "hasattr", "delattr", "object.__setattr__")


def _private_by_name(node: ast.AST) -> str | None:
    """``getattr(obj, "_x")`` (``setattr``, ``hasattr``, ``delattr``, ``object.__setattr__``)
    or ``obj.__dict__["_x"]`` on an object other than ``self`` / ``cls`` (an attribute put on,
    or read from, an object of another class by name): ``obj._x``, else None."""
    if isinstance(node, ast.Call) and ast.unparse(node.func) in _BY_NAME and len(node.args) > 1:
        obj, key = node.args[0], node.args[1]
    elif (
        isinstance(node, ast.Subscript)
        and isinstance(node.value, ast.Attribute)
        and node.value.attr == "__dict__"
    ):
        obj, key = node.value.value, node.slice
    else:
        return None
    if not (isinstance(key, ast.Constant) and isinstance(key.value, str) and _private(key.value)):
        return None
    if isinstance(obj, ast.Name) and obj.id in ("self", "cls"):
        return None
    return f"{ast.unparse(obj)}.{key.value}"


# ------------------------------------------------------------------------------ the project
@pytest.fixture(scope="module")
def project() -> tuple[dict[str, set[str]], list[Import]]:
    return graph(ROOT)


def test_the_graph_sees_the_project(project) -> None:
    edges, imports = project
    assert {"twin.loop", "experiments.spec", "controllers.tracking_pdc"} <= set(edges)
    assert "twin.record" in edges["twin.loop"]  # a module-level edge
    assert any(i.in_function for i in imports)  # the command-line edge's lazy imports


def test_imports_point_one_way(project) -> None:
    edges, _ = project
    assert layer_violations(edges) == []


def test_no_import_cycles(project) -> None:
    edges, _ = project
    assert cycles(edges) == []


def test_function_level_imports_only_at_the_command_line_edge(project) -> None:
    _, imports = project
    assert hidden_imports(imports) == []


def test_the_spec_builds_runs_and_scores_nothing(project) -> None:
    """A run spec is a value: nothing it imports, directly or not (by name included), builds,
    runs or scores a run (issue 23: those moved to the assembly and the runners)."""
    edges, _ = project
    seen, todo = set(), ["experiments.spec"]
    while todo:
        for t in edges[todo.pop()] - seen:
            seen.add(t)
            todo.append(t)
    doers = {
        "experiments.assemble",
        "experiments.scoring",
        "experiments.running",
        "experiments.execute",
        "experiments.self_calibration",
    }
    assert not seen & doers


def test_no_module_reads_another_modules_privates() -> None:
    assert private_reads(ROOT) == []


# ------------------------------------------------------------------------------ the checker
def _tree(tmp_path: Path, files: Mapping[str, str]) -> Path:
    for name, text in files.items():
        path = tmp_path / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    for pkg in PACKAGES:
        (tmp_path / pkg).mkdir(exist_ok=True)
        (tmp_path / pkg / "__init__.py").touch()
    return tmp_path


def test_the_checker_sees_an_upward_import(tmp_path: Path) -> None:
    root = _tree(
        tmp_path,
        {
            "experiments/registry.py": "X = 1\n",
            "controllers/export.py": "from experiments.registry import X\n",
            "twin/plant.py": "def f():\n    from controllers import export\n",
            "identification/fit.py": "from ..controllers.export import Y\n",
            "models/scene.py": "import twin.plant\n",
        },
    )
    edges, _ = graph(root)
    bad = layer_violations(edges)
    assert any(b.startswith("controllers.export -> experiments.registry") for b in bad)
    assert any(b.startswith("twin.plant -> controllers.export") for b in bad)  # in a function
    assert any(b.startswith("identification.fit -> controllers.export") for b in bad)  # relative
    assert any(b.startswith("models.scene -> twin.plant") for b in bad)
    assert len(bad) == 4


def test_the_checker_sees_a_cycle_through_type_checking_and_functions(tmp_path: Path) -> None:
    root = _tree(
        tmp_path,
        {
            "twin/a.py": (
                "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from twin.b import B\n"
            ),
            "twin/b.py": "def f():\n    from twin import c\n",
            "twin/c.py": "from twin.a import *\n",
            "twin/d.py": "import twin.a\n",
        },
    )
    edges, _ = graph(root)
    assert cycles(edges) == [["twin.a", "twin.b", "twin.c"]]


def test_the_checker_sees_a_hidden_import_away_from_the_edge(tmp_path: Path) -> None:
    root = _tree(
        tmp_path,
        {
            "experiments/cmd_run.py": "def main():\n    from experiments import spec\n",
            "experiments/spec.py": (
                "def f():\n    import json\n    import scipy.signal\n    import control\n"
                "class A:\n    def g(self):\n        from twin import plant, fit\n"
            ),
            "twin/plant.py": "",
            "twin/fit.py": "from twin import solve\n",  # heavy through twin.solve
            "twin/solve.py": "import numpy\nimport scipy.optimize\n",
        },
    )
    _, imports = graph(root)
    assert heavy_modules(imports) == {"twin.fit", "twin.solve"}
    assert hidden_imports(imports) == [
        "experiments.spec:2 imports json inside a function",
        "experiments.spec:7 imports twin.plant inside a function",
    ]


def test_the_checker_sees_an_import_by_name(tmp_path: Path) -> None:
    root = _tree(
        tmp_path,
        {
            "experiments/spec.py": (
                "import importlib\n"
                "def calibration(spec):\n"
                '    return importlib.import_module("experiments.calibration").run(spec)\n'
            ),
            "experiments/calibration.py": "from importlib import import_module\n"
            'assemble = import_module("experiments.assemble")\n',
            "experiments/assemble.py": "from experiments import spec\n",
            "experiments/view.py": '__import__("twin.viewer")\n',
            "twin/viewer.py": "",
            "experiments/cli.py": (
                "import importlib\n"
                "def main(name):\n"
                '    return importlib.import_module(f"experiments.cmd_{name}")\n'
            ),
            "experiments/cmd_run.py": "from experiments import cli\n",
        },
    )
    edges, imports = graph(root)
    assert "experiments.calibration" in edges["experiments.spec"]  # in a function
    assert "experiments.assemble" in edges["experiments.calibration"]  # at module level
    assert edges["experiments.view"] == {"twin.viewer"}
    assert cycles(edges) == [
        ["experiments.assemble", "experiments.calibration", "experiments.spec"]
    ]  # the run-time name of the command-line registry is not an edge: no cli <-> cmd_run
    assert hidden_imports(imports) == [
        "experiments.spec:3 imports experiments.calibration inside a function"
    ]


def test_the_checker_sees_a_private_read_across_modules(tmp_path: Path) -> None:
    root = _tree(
        tmp_path,
        {
            "twin/a.py": (
                "_hidden = 1\ndef _f():\n    return _hidden\n"
                "class K:\n    _table = 1\n    def g(self):\n        return K._table\n"
            ),
            "twin/b.py": (
                "from twin.a import _f\n"
                "from .a import _hidden as h\n"
                "from twin import a\n"
                "import twin.a\n"
                "import twin.a as A\n"
                "x = a._hidden + twin.a._hidden + A._f()\n"
                "from twin.a import K\n"
                "y = K._table, K.__name__\n"
            ),
            "twin/c.py": (
                "def f(loop, spec):\n"
                '    loop._drive = getattr(loop, "_drive", None)\n'
                '    object.__setattr__(spec, "_told", 1)\n'
                '    return spec.__dict__["_config"]\n'
            ),
            "twin/ok.py": (
                "from twin.a import *\n"
                "from numpy import _globals\n"
                "from twin import a\n"
                "_own = a.__doc__\n"
                "class K:\n"
                "    def __init__(self):\n"
                "        self._x = _own\n"
                "    def same(self, other):\n"
                '        object.__setattr__(self, "_y", getattr(self, "_x"))\n'
                '        return self._x, other._x, self.__dict__["_y"], getattr(other, "x")\n'
            ),
            "benchmarks/bench.py": "from twin.a import _f\n",
        },
    )
    assert private_reads(root) == [
        "benchmarks.bench:1 imports _f from twin.a",
        "twin.b:1 imports _f from twin.a",
        "twin.b:2 imports _hidden from twin.a",
        "twin.b:6 reads twin.a._f",
        "twin.b:6 reads twin.a._hidden",
        "twin.b:8 reads twin.a.K._table",
        "twin.c:2 reaches loop._drive by name",
        "twin.c:3 reaches spec._told by name",
        "twin.c:4 reaches spec._config by name",
    ]
