"""The package's folders are its layers, and they point one way.

The layers are the ones drawn in ``quadtank/__init__.py``. Each layer is a
set of rooms: a subpackage (``core/``, ``plant/``, ...) or a top-level
module (``__init__``; ``__main__`` belongs to ``cli/``). A room may import from its own layer or
any layer below; every import counts, also one made inside a function.
Checked here:

- every room has a layer, and the package docstring draws every layer;
- no upward import between rooms;
- no import cycle, neither between rooms nor between modules;
- at most :data:`MAX_FLOORS` floors, counted over the rooms;
- no private name of one module used in another;
- every module is at most :data:`MAX_LINES` lines, and every function body
  (its docstring aside) at most :data:`MAX_BODY`;
- tests mirror modules: each module has a test file named after it or after
  its subpackage.
"""

import ast
import re
from pathlib import Path

import pytest

import quadtank

PACKAGE = Path(quadtank.__file__).parent
LAYERS = (
    ("utilities", {"core"}),
    ("plant", {"plant"}),
    ("data", {"data"}),
    ("models", {"models", "koopman", "estimation"}),
    ("control and loop", {"nmpc", "controllers", "loop", "rig"}),
    ("studies and course", {"sysid", "studies", "course"}),
    ("report and CLI", {"plotting", "report", "cli", "__init__"}),
)
LAYER = {room: i for i, (_, rooms) in enumerate(LAYERS) for room in rooms}
#: Most floors the package may have: a room stands one floor above the highest room it imports.
MAX_FLOORS = 10
#: Longest module [lines].
MAX_LINES = 600
#: Longest function body, its docstring aside [lines].
MAX_BODY = 60
#: Most parameters a function takes, ``self`` and ``cls`` aside (more: a frozen settings object) [-].
MAX_PARAMETERS = 8
FILES = sorted(PACKAGE.rglob("*.py"))


def _module(path: Path) -> str:
    parts = path.relative_to(PACKAGE).with_suffix("").parts
    if parts[-1] == "__init__" and len(parts) > 1:
        parts = parts[:-1]
    return ".".join(parts)


MODULES = {_module(p): p for p in FILES}


def _room(module: str) -> str:
    """The room of a module: its subpackage (``python -m quadtank``'s ``__main__`` is the CLI's)."""
    return "cli" if module == "__main__" else module.split(".")[0]


def _imports(module: str) -> set:
    """Package modules imported by ``module`` (relative or absolute, anywhere in its file)."""
    path = MODULES[module]
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)] + ([node.module] if node.module else [])
            elif (node.module or "").split(".")[0] == "quadtank":
                base = node.module.split(".")[1:]
            else:
                continue
            for alias in node.names:
                child = ".".join(base + [alias.name])
                out.add(child if child in MODULES else ".".join(base))
        elif isinstance(node, ast.Import):
            out |= {a.name.split(".", 1)[1] for a in node.names if a.name.startswith("quadtank.")}
    return {m for m in out if m in MODULES} - {module}


GRAPH = {m: _imports(m) for m in MODULES}
ROOMS = sorted({_room(m) for m in MODULES})
ROOM_GRAPH = {r: {_room(n) for m in MODULES if _room(m) == r for n in GRAPH[m]} - {r} for r in ROOMS}


def test_every_room_has_a_layer():
    assert set(ROOMS) == set(LAYER), f"rooms without a layer, or layers without a room: {set(ROOMS) ^ set(LAYER)}"


def test_every_folder_is_a_subpackage_that_says_what_it_holds():
    for folder in sorted(p for p in PACKAGE.iterdir() if p.is_dir() and p.name != "__pycache__"):
        init = folder / "__init__.py"
        assert init.is_file(), f"{folder.name}/ has no __init__.py"
        assert ast.get_docstring(ast.parse(init.read_text())), f"{folder.name}/__init__.py says nothing"


def test_the_package_docstring_draws_every_layer():
    doc = quadtank.__doc__
    for name, rooms in LAYERS:
        assert name in doc, name
        for room in rooms - {"__init__", "__main__"}:
            assert f"{room}/" in doc, room


@pytest.mark.parametrize("room", ROOMS)
def test_no_upward_import(room):
    upward = {r for r in ROOM_GRAPH[room] if LAYER[r] > LAYER[room]}
    assert not upward, f"{room} ({LAYERS[LAYER[room]][0]}) imports from a higher layer: {sorted(upward)}"


def _acyclic(graph: dict) -> None:
    state = {}

    def visit(m, path):
        state[m] = "open"
        for n in sorted(graph[m]):
            if state.get(n) == "open":
                raise AssertionError(f"import cycle: {' -> '.join(path + [m, n])}")
            if n not in state:
                visit(n, path + [m])
        state[m] = "done"

    for m in sorted(graph):
        if m not in state:
            visit(m, [])


def test_no_import_cycle_between_rooms():
    _acyclic(ROOM_GRAPH)


def test_no_import_cycle_between_modules():
    _acyclic(GRAPH)


def test_the_house_is_low():
    """At most :data:`MAX_FLOORS` floors, counted from the imports between rooms."""
    _acyclic(ROOM_GRAPH)
    floors = {}

    def floor(r):
        if r not in floors:
            floors[r] = 1 + max((floor(n) for n in ROOM_GRAPH[r]), default=0)
        return floors[r]

    top = max(floor(r) for r in ROOMS)
    chain, r = [], max(floors, key=floors.get)
    while True:
        chain.append(r)
        below = sorted(n for n in ROOM_GRAPH[r] if floors[n] == floors[r] - 1)
        if not below:
            break
        r = below[0]
    assert top <= MAX_FLOORS, f"{top} floors, for example {' -> '.join(chain)}"


LEAVES = {m.rsplit(".", 1)[-1] for m in MODULES}
PRIVATE = re.compile(r"\b([a-z][a-z_0-9]*)\.(_[a-z][A-Za-z0-9_]*)\b")
PRIVATE_IMPORT = re.compile(r"^\s*from\s+(\S+)\s+import\s+\(?([^\n)]*)", re.MULTILINE)


@pytest.mark.parametrize("path", FILES + sorted(Path(PACKAGE.parent, "book").rglob("*.md"))
                         + sorted(Path(PACKAGE.parent, "benchmarks").glob("*.py")),
                         ids=lambda p: str(p.relative_to(PACKAGE.parent)))
def test_no_private_name_is_used_outside_its_module(path):
    """Neither ``module._name`` nor ``from module import _name`` of another package module."""
    text = path.read_text()
    own = path.stem
    hits = [f"{m}.{n}" for m, n in PRIVATE.findall(text) if m in LEAVES and m != own]
    for module, names in PRIVATE_IMPORT.findall(text):
        if module.startswith(("quadtank", ".")):
            hits += [f"{module}.{n.strip()}" for n in names.split(",") if n.strip().startswith("_")
                     and not n.strip().startswith("__")]
    assert not hits, f"{path.name} uses private names of other modules: {sorted(set(hits))}"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_one_concept_per_module_and_modules_stay_short(module):
    lines = len(MODULES[module].read_text().splitlines())
    assert lines <= MAX_LINES, f"quadtank.{module}: {lines} lines"


def _body_lines(node) -> int:
    first = node.body[0]
    docstring = isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) and isinstance(first.value.value, str)
    start = first.end_lineno + 1 if docstring and len(node.body) > 1 else first.lineno
    return node.end_lineno - start + 1


@pytest.mark.parametrize("module", sorted(MODULES))
def test_function_bodies_stay_short(module):
    tree = ast.parse(MODULES[module].read_text())
    long = [f"{f.name} ({_body_lines(f)} lines)" for f in ast.walk(tree)
            if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef)) and _body_lines(f) > MAX_BODY]
    assert not long, f"quadtank.{module}: bodies over {MAX_BODY} lines: {long}"


def _parameters(node) -> list:
    a = node.args
    return [x.arg for x in a.posonlyargs + a.args + a.kwonlyargs if x.arg not in ("self", "cls")]


@pytest.mark.parametrize("module", sorted(MODULES))
def test_functions_take_few_parameters(module):
    tree = ast.parse(MODULES[module].read_text())
    many = [f"{f.name} ({len(_parameters(f))})" for f in ast.walk(tree)
            if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef)) and len(_parameters(f)) > MAX_PARAMETERS]
    assert not many, f"quadtank.{module}: functions of more than {MAX_PARAMETERS} parameters: {many}"


def test_the_parameter_count_sees_every_kind_of_parameter():
    tree = ast.parse("def f(a, /, b, *args, c, d=1, **kw): pass\nclass C:\n    def m(self, x): pass")
    found = {f.name: _parameters(f) for f in ast.walk(tree) if isinstance(f, ast.FunctionDef)}
    assert found == {"f": ["a", "b", "c", "d"], "m": ["x"]}


TESTS = Path(__file__).parent


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m not in ("__init__",) and "." in m
                                          or m == "__main__"))
def test_every_module_has_a_test_file(module):
    """Tests mirror modules: ``test_<module>.py``, or ``test_<subpackage>.py`` for a subpackage's modules."""
    if module == "__main__" or module.startswith("cli"):
        candidates = ["cli"]
    else:
        candidates = [module.rsplit(".", 1)[-1], module.split(".")[0]]
    assert any((TESTS / f"test_{c}.py").exists() for c in candidates), (
        f"no tests/test_{candidates[0]}.py for quadtank.{module}")


#: Longest module of the report package [lines].
REPORT_MAX_LINES = 400


@pytest.mark.parametrize("path", sorted((PACKAGE / "report").glob("*.py")), ids=lambda p: p.name)
def test_the_report_only_formats(path):
    """Each report module is short and never fits, trains, simulates or runs a test: it formats results."""
    text = path.read_text()
    assert len(text.splitlines()) <= REPORT_MAX_LINES, f"{path.name}: {len(text.splitlines())} lines"
    work = re.compile(r"\b(fit_models|fit_bilinear|fit_linear|identify|refit|train|tune_\w+|simulate\w*|run_batch|"
                      r"run_study|nonminimum_study|horizon_study|compare|compare_formulations|k_step|depth_curves?|"
                      r"horizon_errors|range_errors|step_responses|analyse|estimate)\(")
    calls = sorted({m.group(1) for m in work.finditer(text)})
    assert not calls, f"{path.name} computes: {calls}"
