"""The import contracts of `make lint` (pyproject.toml, [tool.importlinter]) hold, and break
when a module imports across them, even from inside a function."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")


def lint_imports(tree: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(tree)}  # the copy's packages before the installed ones
    return subprocess.run(
        [str(LINT_IMPORTS), "--no-cache"], cwd=tree, env=env, capture_output=True, text=True, timeout=120
    )


@pytest.fixture(scope="module")
def tree(tmp_path_factory) -> Path:
    """A copy of the packages and pyproject.toml, to plant imports in."""
    out = tmp_path_factory.mktemp("layers")
    for package in ("simdata", "driveguard", "towns"):
        shutil.copytree(ROOT / package, out / package, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", out / "pyproject.toml")
    return out


def test_the_project_keeps_its_import_contracts(tree):
    result = lint_imports(tree)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "0 broken" in result.stdout


@pytest.mark.parametrize(
    ("module", "statement", "contract"),
    [
        # the town layer reaching up into the renderer
        ("simdata/town/recipe.py", "from simdata.render import weather", "simdata's layers"),
        # a cycle inside one layer: ground stands on geometry
        ("simdata/world/geometry.py", "from simdata.world import ground", "cycles"),
        # the dataset format pulling in shapely
        ("simdata/dataset/format.py", "import shapely", "reading a dataset"),
        # OpenGL outside the render layer
        ("simdata/dataset/check.py", "import OpenGL", "OpenGL only in the render"),
    ],
)
def test_a_forbidden_import_breaks_a_contract(tree, module, statement, contract):
    """Planted inside a function, where a lazy import would hide it from a reader."""
    path = tree / module
    original = path.read_text()
    try:
        path.write_text(f"{original}\n\ndef _planted():\n    {statement}  # noqa\n")
        result = lint_imports(tree)
    finally:
        path.write_text(original)
    assert result.returncode != 0
    broken = result.stdout.split("Broken contracts", 1)[-1]
    assert contract in broken, result.stdout


def test_reading_a_dataset_loads_no_3d_world_and_no_opengl():
    """`import simdata.dataset` (what driveguard reads datasets with), checked as Python runs it."""
    result = subprocess.run(
        [sys.executable, "-X", "importtime", "-c", "import simdata.dataset"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 0, result.stderr
    loaded = {line.rsplit("|", 1)[-1].strip() for line in result.stderr.splitlines() if "|" in line}
    assert "simdata.dataset.format" in loaded
    heavy = {m for m in loaded if m.split(".")[0] in ("pyrender", "OpenGL", "shapely", "trimesh", "libsumo")}
    assert not heavy, sorted(heavy)[:5]
