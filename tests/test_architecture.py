"""The package's layers point one way: no import cycle, no upward import, no private name used across modules.

The layers are the ones drawn in ``quadtank/__init__.py``; a module may
import from its own layer or any layer below. Every import counts, also one
made inside a function.
"""

import ast
import re
from pathlib import Path

import pytest

import quadtank

PACKAGE = Path(quadtank.__file__).parent
LAYERS = (
    ("utilities", {"_checks", "settings", "cache", "casadi_tools", "names"}),
    ("plant and signals", {"plant", "signals", "references", "metrics"}),
    ("models and data", {"models", "dataset", "roles", "setting"}),
    ("methods", {"estimation", "evaluation", "koopman", "pinn", "nmpc", "stats"}),
    ("closed loop", {"results", "simulator"}),
    ("controllers", {"pid", "controllers"}),
    ("experiments", {"identification", "tuning", "pipeline", "batch", "robustness", "examples", "grading",
                     "assignments"}),
    ("report and CLI", {"plotting", "report", "__main__", "__init__"}),
)
LAYER = {module: i for i, (_, modules) in enumerate(LAYERS) for module in modules}
#: Subpackages, each counted as one module of its layer (its files are read together).
SUBPACKAGES = ("report",)
MODULES = sorted({p.stem for p in PACKAGE.glob("*.py")} | set(SUBPACKAGES))
#: Most floors the package may have: a module stands one floor above the highest module it imports.
MAX_FLOORS = 10


def _files(module: str) -> list:
    """The source files of a module, and how deep each sits below the package (0 or 1)."""
    if module in SUBPACKAGES:
        return [(path, 1) for path in sorted((PACKAGE / module).glob("*.py"))]
    return [(PACKAGE / f"{module}.py", 0)]


def _imports(module: str) -> set:
    """Package modules imported by ``module`` (relative or absolute, anywhere in its files)."""
    out = set()
    for path, depth in _files(module):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                if node.level == depth + 1 or (node.level == 0 and (node.module or "").split(".")[0] == "quadtank"):
                    parts = (node.module or "").split(".")
                    if node.level == 0:
                        parts = parts[1:]
                    if parts and parts[0] in LAYER:
                        out.add(parts[0])
                    elif not parts or not parts[0]:
                        out |= {a.name for a in node.names if a.name in LAYER}
            elif isinstance(node, ast.Import):
                out |= {a.name.split(".")[1] for a in node.names if a.name.startswith("quadtank.")}
    return out - {module}


GRAPH = {m: _imports(m) for m in MODULES}


def test_every_module_has_a_layer():
    assert set(MODULES) == set(LAYER), f"modules without a layer: {set(MODULES) ^ set(LAYER)}"


def test_the_package_docstring_draws_every_layer():
    doc = quadtank.__doc__
    for name, modules in LAYERS:
        assert name in doc, name
        for module in modules - {"__init__", "__main__"}:
            assert module in doc, module


@pytest.mark.parametrize("module", MODULES)
def test_no_upward_import(module):
    upward = {m for m in GRAPH[module] if LAYER[m] > LAYER[module]}
    assert not upward, f"{module} ({LAYERS[LAYER[module]][0]}) imports from a higher layer: {sorted(upward)}"


def _floors() -> dict:
    floors = {}

    def floor(m):
        if m not in floors:
            floors[m] = 1 + max((floor(n) for n in GRAPH[m]), default=0)
        return floors[m]

    for m in MODULES:
        floor(m)
    return floors


def test_the_house_is_low():
    """At most :data:`MAX_FLOORS` floors, counted from the imports (the cycle test keeps the count finite)."""
    test_no_import_cycle()
    floors = _floors()
    top = max(floors.values())
    chain, m = [], max(floors, key=floors.get)
    while True:
        chain.append(m)
        below = [n for n in GRAPH[m] if floors[n] == floors[m] - 1]
        if not below:
            break
        m = sorted(below)[0]
    assert top <= MAX_FLOORS, f"{top} floors, for example {' -> '.join(chain)}"


def test_no_import_cycle():
    state = {}

    def visit(m, path):
        state[m] = "open"
        for n in GRAPH[m]:
            if state.get(n) == "open":
                raise AssertionError(f"import cycle: {' -> '.join(path + [m, n])}")
            if n not in state:
                visit(n, path + [m])
        state[m] = "done"

    for m in MODULES:
        if m not in state:
            visit(m, [])


PRIVATE = re.compile(r"\b(?!_checks\b)([a-z][a-z_]*)\.(_[a-z][A-Za-z0-9_]*)\b")


@pytest.mark.parametrize("path", sorted(PACKAGE.rglob("*.py")) + sorted(Path(PACKAGE.parent, "book").rglob("*.md"))
                         + sorted(Path(PACKAGE.parent, "benchmarks").glob("*.py")), ids=lambda p: p.name)
def test_no_private_name_is_used_outside_its_module(path):
    """``module._name`` of another package module is not used (``_checks`` is the package's shared private module)."""
    text = path.read_text()
    own = path.stem
    hits = [f"{m}.{n}" for m, n in PRIVATE.findall(text) if m in LAYER and m != own]
    assert not hits, f"{path.name} uses private names of other modules: {sorted(set(hits))}"


@pytest.mark.parametrize("module", [m for m in MODULES if m != "__init__"])
def test_every_module_has_its_own_test_file(module):
    """Tests mirror modules: ``test_<module>.py`` (``test_cli.py`` for ``__main__``)."""
    name = "cli" if module == "__main__" else module.lstrip("_")
    assert (Path(__file__).parent / f"test_{name}.py").exists(), f"no tests/test_{name}.py for quadtank.{module}"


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
