"""One error hierarchy (issue 10 item 3): every exception class the project defines derives
from :class:`config.errors.FtcError` and keeps the builtin base its callers catch."""
from __future__ import annotations

import ast
import builtins
import importlib
from pathlib import Path

import pytest

from config.errors import FtcError
from harness import ROOT

SKIP_DIRS = {"build", "dist", "out", "__pycache__"}


def project_sources() -> list[Path]:
    """Every Python file of the tree (not the venv, caches or build output)."""
    out = []
    for path in sorted(ROOT.rglob("*.py")):
        parts = path.relative_to(ROOT).parts[:-1]
        if any(p.startswith(".") or p in SKIP_DIRS or p.endswith(".egg-info") for p in parts):
            continue
        out.append(path)
    return out


def _base_name(node: ast.expr) -> str:
    """Last component of a base-class expression (``pkg.mod.Name`` -> ``Name``)."""
    if isinstance(node, ast.Attribute):
        return node.attr
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Subscript):           # Generic[T] and the like
        return _base_name(node.value)
    return ""


def _is_builtin_exception(name: str) -> bool:
    obj = getattr(builtins, name, None)
    return isinstance(obj, type) and issubclass(obj, BaseException)


def project_exceptions() -> dict[str, tuple[set[str], list[str]]]:
    """class name -> (its base names, where it is defined) for every class of the tree that
    derives (through builtins or other project classes) from an exception."""
    classes: dict[str, tuple[set[str], list[str]]] = {}
    for path in project_sources():
        tree = ast.parse(path.read_text(), str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef):
                bases, where = classes.setdefault(node.name, (set(), []))
                bases.update(_base_name(b) for b in node.bases)
                where.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    exc: set[str] = set()
    grew = True
    while grew:
        grew = False
        for name, (bases, _) in classes.items():
            if name not in exc and any(_is_builtin_exception(b) or b in exc for b in bases):
                exc.add(name)
                grew = True
    return {name: classes[name] for name in sorted(exc)}


def test_every_project_exception_derives_from_ftc_error() -> None:
    found = project_exceptions()
    assert "FtcError" in found and "ConfigError" in found, sorted(found)   # the scan works
    reach: dict[str, bool] = {"FtcError": True}

    def derives(name: str, seen: frozenset[str] = frozenset()) -> bool:
        if name not in reach:
            bases = found.get(name, (set(), []))[0]
            reach[name] = any(b not in seen and b in found and derives(b, seen | {name})
                              for b in bases)
        return reach[name]

    bad = [f"{name} ({', '.join(found[name][1])})" for name in found if not derives(name)]
    assert not bad, "exceptions not deriving from config.errors.FtcError: " + "; ".join(bad)


# (module, class, the builtin base its callers catch)
KNOWN = [("config", "ConfigError", ValueError),
         ("aerosonde.airframe", "AirframeError", ValueError),
         ("aerosonde.trim", "TrimError", ValueError),
         ("aerosonde.linearise", "LinearisationError", ValueError),
         ("ftc_service.core.observer", "DesignError", ValueError),
         ("ftc_service.evaluation.executor", "ExecutorError", RuntimeError),
         ("ftc_service.service", "FatalError", RuntimeError),
         ("ftc_service.bus", "BusError", RuntimeError),
         ("sim_bridge.cli", "UsageError", Exception)]


@pytest.mark.parametrize("module,name,builtin", KNOWN, ids=[k[1] for k in KNOWN])
def test_project_errors_keep_their_builtin_base(module, name, builtin):
    cls = getattr(importlib.import_module(module), name)
    assert issubclass(cls, FtcError) and issubclass(cls, builtin)
    err = cls("one line")
    assert isinstance(err, FtcError) and str(err) == "one line"


def test_ftc_error_is_at_the_bottom_of_the_import_graph():
    tree = ast.parse((ROOT / "config" / "errors.py").read_text())
    imports = [n for n in ast.walk(tree) if isinstance(n, ast.Import | ast.ImportFrom)]
    assert all(isinstance(n, ast.ImportFrom) and n.module == "__future__" for n in imports)
