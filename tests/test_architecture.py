"""The house rules that hold the package together, checked on the source tree (AST, nothing imported):

* no import cycles between trajdb's modules, counting imports inside functions too (a lazy import does
  not make a cycle harmless, it only hides it from the interpreter); only imports under
  ``if TYPE_CHECKING:`` are left out, since they never run;
* layers point one way: every module belongs to one layer of :data:`LAYERS`, and imports only modules of
  its own layer or of layers below it;
* modules stay at most :data:`MAX_LINES` lines.

A new module must be given a layer here (the failure says which); that is the moment to decide where it
belongs.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "trajdb"

MAX_LINES = 500

#: Layers from the ground up; a module belongs to the first entry that is its name or a package above it.
LAYERS: list[tuple[str, ...]] = [
    # 0: no physics, no other trajdb module needed
    ("trajdb._version", "trajdb._jit", "trajdb.checks", "trajdb.params", "trajdb.paths", "trajdb.cluster",
     "trajdb.kinematics", "trajdb.signals"),
    # 1: constants and relations, files, measured data
    ("trajdb.physics", "trajdb.fluid_thresholds", "trajdb.beds", "trajdb.io", "trajdb.locks", "trajdb.lookup_cache",
     "trajdb.fluxlaws", "trajdb.measurements", "trajdb.instruments", "trajdb.scaling"),
    # 2: compiled kernels and wind profiles
    ("trajdb.integrators", "trajdb.wind", "trajdb.turbulence", "trajdb.lookup_layout", "trajdb.lookup_ir", "trajdb.lookup_vmath",
     "trajdb.lookup_cells", "trajdb.lookup_kernels", "trajdb.stochastic_kernels"),
    # 3: trajectories, grids and impact models
    ("trajdb.trajectory", "trajdb.flight_path", "trajdb.reference", "trajdb.grid", "trajdb.impact",
     "trajdb.entrainment"),
    # 4: databases, the lookup in them, and what is made from them
    ("trajdb.database_files", "trajdb.database", "trajdb.lookup_args", "trajdb.lookup_fixed", "trajdb.lookup_z0",
     "trajdb.surrogate", "trajdb.validation", "trajdb.family", "trajdb.calibration_data", "trajdb.calibration",
     "trajdb.stochastic_db", "trajdb.stochastic_lookup", "trajdb.stochastic_validation",
     "trajdb.stochastic_family"),
    # 5: the one setup layer
    ("trajdb.setup",),  # trajdb.setup.keys (every key of a setup, from its declarations) included
    # 6: the simulators
    ("trajdb.simulate",),
    # 7: studies built on the simulators
    ("trajdb.studies",),
    # 8: figures: they draw what they are given
    ("trajdb.plots",),
    # 9: reports (run studies, write tables, call the plots) and the command line
    ("trajdb.reports", "trajdb.cli"),
    # 10: the package's front door
    ("trajdb",),
]


def _modules() -> dict[str, Path]:
    mods = {}
    for p in sorted(ROOT.rglob("*.py")):
        parts = p.relative_to(ROOT.parent).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods[".".join(parts)] = p
    return mods


def _imports(mods: dict[str, Path]) -> dict[str, set[str]]:
    """Every trajdb module each module imports, at any depth of its code."""
    out = {}
    for name, path in mods.items():
        is_pkg = path.name == "__init__.py"
        found: set[str] = set()

        def add(target: str) -> None:
            while target and target not in mods:
                target = target.rpartition(".")[0]
            if target and target != name:
                found.add(target)

        tree = ast.parse(path.read_text(), str(path))
        typing_only = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If) and _is_type_checking(node.test)
                       for stmt in node.body for n in ast.walk(stmt)}
        for node in ast.walk(tree):
            if id(node) in typing_only:
                continue
            if isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.split(".")[0] == "trajdb":
                        add(a.name)
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    pkg = name.split(".") if is_pkg else name.split(".")[:-1]
                    pkg = pkg[: len(pkg) - (node.level - 1)]
                    base = ".".join(pkg + ([base] if base else []))
                if base.split(".")[0] != "trajdb":
                    continue
                for a in node.names:
                    sub = f"{base}.{a.name}"
                    add(sub if sub in mods else base)
        out[name] = found
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _layer(name: str) -> int | None:
    best = None
    for i, entries in enumerate(LAYERS):
        for e in entries:
            if (name == e or name.startswith(e + ".")) and (best is None or len(e) > best[1]):
                best = (i, len(e))
    return None if best is None else best[0]


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out = []
    counter = 0
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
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
    return out


def test_cycle_finder_finds_a_cycle():
    # the check below would pass vacuously if the finder never found anything
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycles():
    cycles = _cycles(_imports(_modules()))
    assert cycles == [], f"import cycles: {cycles}"


def test_every_module_has_a_layer():
    missing = [m for m in _modules() if _layer(m) is None]
    assert missing == [], f"modules without a layer in tests/test_architecture.py LAYERS: {missing}"


def test_no_upward_imports():
    mods = _modules()
    bad = []
    for name, targets in _imports(mods).items():
        mine = _layer(name)
        for t in sorted(targets):
            theirs = _layer(t)
            if mine is not None and theirs is not None and theirs > mine:
                bad.append(f"{name} (layer {mine}) imports {t} (layer {theirs})")
    assert bad == [], "upward imports:\n" + "\n".join(bad)


def test_modules_stay_small():
    sizes = {name: len(p.read_text().splitlines()) for name, p in _modules().items()}
    long = {name: n for name, n in sizes.items() if n > MAX_LINES}
    assert long == {}, f"modules over {MAX_LINES} lines: {long}"
