"""The shape of the code: one `frisch` package, families as packages, no private reach-ins.

These are the rules of docs/architecture.md, checked so that they stay true:

- pyproject.toml lists exactly the folders that are packages (a wheel needs the
  list; an editable install would hide a missing entry);
- a wheel installs one top-level import package, ``frisch``;
- no module over 400 lines, no module (other than a package's ``__init__``)
  that only re-exports;
- no ``_``-prefixed module or name imported from outside the package that owns
  it (a family may use ``frisch.estimators._base``, its parent's; ``frisch.service``
  uses ``frisch.estimators`` through its public API, and no family another's
  private parts);
- dependencies point one way: ``clients -> wire <- service -> estimators``.
"""

from __future__ import annotations

import ast
import re
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
PACKAGE_DIR: dict[str, str] = PYPROJECT["tool"]["setuptools"]["package-dir"]
MAX_LINES = 400


def _modules() -> dict[str, Path]:
    """Dotted module name -> file, for every module of the product."""
    out = {}
    for pkg, folder in PACKAGE_DIR.items():
        base = ROOT / folder
        for path in sorted(base.rglob("*.py")):
            rel = path.relative_to(base).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            out[".".join([pkg, *parts])] = path
    return out


MODULES = _modules()


def _package_of(name: str, path: Path) -> str:
    return name if path.name == "__init__.py" else name.rpartition(".")[0]


def test_pyproject_lists_every_package_folder() -> None:
    found = {name for name, path in MODULES.items() if path.name == "__init__.py"}
    assert set(PYPROJECT["tool"]["setuptools"]["packages"]) == found


def test_the_distribution_installs_one_top_level_package(tmp_path: Path) -> None:
    # built from a copy of the tracked files: an in-tree build/ could hold stale modules
    src = tmp_path / "src"
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT,
                           capture_output=True, text=True, check=True).stdout.split()
    for name in files:
        if (ROOT / name).is_file():
            (src / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, src / name)
    out = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps",
                          "--no-build-isolation", "-q", "-w", str(tmp_path), str(src)],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    (wheel,) = tmp_path.glob("frisch_eiv-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert tops == {"frisch"}
    for must in ("frisch/estimators/static/__init__.py", "frisch/service/daemon.py",
                 "frisch/clients/cli/__main__.py", "frisch/wire/samples.py"):
        assert must in names
    entry = zipfile.ZipFile(wheel).read(
        next(n for n in names if n.endswith("entry_points.txt"))).decode()
    assert "frischd = frisch.service.main:main" in entry
    assert "frisch = frisch.clients.cli:main" in entry


@pytest.mark.parametrize("name", sorted(MODULES))
def test_module_size_and_substance(name: str) -> None:
    path = MODULES[name]
    lines = path.read_text().count("\n")
    assert lines <= MAX_LINES, f"{path.relative_to(ROOT)} has {lines} lines (> {MAX_LINES})"
    if path.name == "__init__.py":
        return
    tree = ast.parse(path.read_text())
    body = [n for n in tree.body
            if not isinstance(n, (ast.Import, ast.ImportFrom))
            and not (isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant))
            and not (isinstance(n, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == "__all__" for t in n.targets))]
    assert body, f"{path.relative_to(ROOT)} only re-exports"


def _imports(name: str, path: Path) -> list[tuple[str, str]]:
    """(imported module, imported name or '') for every import of a module."""
    pkg = _package_of(name, path)
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")
                base = base[:len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out += [(mod, a.name) for a in node.names]
        elif isinstance(node, ast.Import):
            out += [(a.name, "") for a in node.names]
    return out


@pytest.mark.parametrize("name", sorted(MODULES))
def test_no_private_name_crosses_a_package(name: str) -> None:
    path = MODULES[name]
    pkg = _package_of(name, path)
    for mod, imported in _imports(name, path):
        if not mod.startswith("frisch"):
            continue
        full = f"{mod}.{imported}" if imported else mod
        parts = full.split(".")
        for i, part in enumerate(parts):
            if part.startswith("_") and not part.startswith("__"):
                owner = ".".join(parts[:i])      # the package that keeps it private
                assert pkg == owner or pkg.startswith(owner + "."), (
                    f"{name} imports {full}: a private name of {owner}")
                break


LAYERS = {"frisch.clients": {"frisch.wire", "frisch.estimators", "frisch.clients", "frisch"},
          "frisch.service": {"frisch.wire", "frisch.estimators", "frisch.service", "frisch"},
          "frisch.wire": {"frisch.wire"},
          "frisch.estimators": {"frisch.estimators"}}


@pytest.mark.parametrize("name", sorted(MODULES))
def test_dependencies_point_one_way(name: str) -> None:
    layer = next((k for k in LAYERS if name == k or name.startswith(k + ".")), None)
    if layer is None:
        return
    for mod, imported in _imports(name, MODULES[name]):
        if not mod.startswith("frisch"):
            continue
        target = mod if mod != "frisch" or not imported else f"frisch.{imported}"
        top = ".".join(target.split(".")[:2]) if target.count(".") else target
        if top.split(".")[-1].startswith("__"):      # frisch.__version__: the root package
            top = "frisch"
        assert top in LAYERS[layer], f"{name} imports {target}: {layer} may not use {top}"


def test_no_swallowed_module_not_found_error() -> None:
    for name, path in MODULES.items():
        assert not re.search(r"except\s+\(?[^)\n]*ModuleNotFoundError", path.read_text()), name
