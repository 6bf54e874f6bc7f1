"""Layers: trajdb.plots only draws; running studies and writing files is trajdb.reports' (and the CLI's)."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import trajdb

PLOTS = Path(trajdb.__file__).parent / "plots"
#: What no plot module may import: the studies and simulators (running things), the database, the lookup and
#: direct integration (computing things), file I/O, and the layers above plots.
FORBIDDEN = ("trajdb.studies", "trajdb.simulate", "trajdb.database", "trajdb.surrogate", "trajdb.io",
             "trajdb.trajectory", "trajdb.reports", "trajdb.cli")


def _forbidden(name: str) -> bool:
    return any(name == f or name.startswith(f + ".") for f in FORBIDDEN)


def _imports(tree: ast.AST) -> list[tuple[int, str]]:
    """Every module an ``import`` or ``from ... import`` names, at any depth (also inside functions)."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            base = node.module if node.level == 0 else f"trajdb.plots.{node.module}"
            out.append((node.lineno, base))
            out += [(node.lineno, f"{base}.{a.name}") for a in node.names]  # from trajdb import io
    return out


def _plot_modules() -> list[Path]:
    return sorted(PLOTS.glob("*.py"))


def test_the_plot_modules_are_found():
    names = {p.stem for p in _plot_modules()}
    assert {"style", "chapter2", "chapter4", "fluxes", "study_maps"} <= names


@pytest.mark.parametrize("path", _plot_modules(), ids=lambda p: p.stem)
def test_no_plot_module_imports_a_layer_that_runs_or_writes(path):
    bad = [f"line {line}: {name}" for line, name in _imports(ast.parse(path.read_text())) if _forbidden(name)]
    assert bad == [], f"{path.name} imports {bad}"


def test_the_import_check_sees_what_it_forbids():
    tree = ast.parse("import trajdb.io\nfrom trajdb import database\ndef f():\n    from trajdb.studies.flux import x\n"
                     "from trajdb.plots.style import CMAP\nfrom .style import LABELS\n")
    assert [name for _, name in _imports(tree) if _forbidden(name)] == ["trajdb.io", "trajdb.database",
                                                                       "trajdb.studies.flux", "trajdb.studies.flux.x"]


def test_importing_every_plot_module_loads_none_of_them():
    """Also not through another module: importing trajdb.plots.* leaves the forbidden layers unloaded."""
    mods = ", ".join(f"trajdb.plots.{p.stem}" for p in _plot_modules() if p.stem != "__init__")
    code = (f"import sys, {mods}\n"
            f"bad = sorted(m for m in sys.modules if any(m == f or m.startswith(f + '.') for f in {FORBIDDEN!r}))\n"
            "assert not bad, bad\n"
            "assert 'matplotlib.pyplot' not in sys.modules, 'pyplot imported'\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
