"""The wheel holds every module and data file of the working tree, at its ``flexobs/...`` path.

The import package ``flexobs`` is assembled from folders at the repository root
(``[tool.setuptools.package-dir]`` in ``pyproject.toml``), and setuptools installs only the
packages listed in ``[tool.setuptools] packages``: these tests catch a subpackage that was
added to the tree but not to that list, or a data file that the package data misses.
"""

from __future__ import annotations

import email.parser
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

import flexobs

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
PACKAGE_DIR: dict[str, str] = PYPROJECT["tool"]["setuptools"]["package-dir"]
PACKAGES: list[str] = PYPROJECT["tool"]["setuptools"]["packages"]
# What the build needs of the tree: the package folders and the files pyproject.toml names.
BUILD_INPUTS = ["pyproject.toml", "LICENSE", "README.md", *PACKAGE_DIR.values()]


def _source_files(pattern: str, package: str = "flexobs") -> dict[str, Path]:
    """Map each file matching ``pattern`` under the folders of ``package`` to its wheel path."""
    found: dict[str, Path] = {}
    for name, folder in PACKAGE_DIR.items():
        if name != package and not name.startswith(package + "."):
            continue
        base = ROOT / folder
        for path in base.rglob(pattern):
            rel = path.relative_to(base)
            if "__pycache__" in rel.parts or not path.is_file():
                continue
            found["/".join([*name.split("."), *rel.parts])] = path
    return found


def test_package_dirs_exist() -> None:
    for name, folder in PACKAGE_DIR.items():
        assert (ROOT / folder).is_dir(), f"package-dir maps {name} to missing folder {folder}/"
        assert name in PACKAGES, f"{name} is in package-dir but not in packages"


def test_every_subpackage_is_listed() -> None:
    """Each folder holding a module is a package named in ``[tool.setuptools] packages``."""
    wanted = {path.rsplit("/", 1)[0].replace("/", ".") for path in _source_files("*.py")}
    missing = sorted(wanted - set(PACKAGES))
    assert not missing, (
        f"add {missing} to [tool.setuptools] packages in pyproject.toml "
        "(and give each folder an __init__.py)"
    )


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Build the wheel from a copy of the tree, so that no build output lands in the repo."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info")
    for name in BUILD_INPUTS:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=ignore)
        elif path.is_file():
            shutil.copy2(path, src / name)
    dist = tmp / "dist"
    proc = subprocess.run(
        [sys.executable, "-m", "build", "--wheel", "--no-isolation", "--outdir", str(dist), "."],
        cwd=src,
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, f"wheel build failed:\n{proc.stdout}\n{proc.stderr}"
    (built,) = dist.glob("flexobs-*.whl")
    return built


@pytest.fixture(scope="module")
def wheel_names(wheel: Path) -> set[str]:
    with zipfile.ZipFile(wheel) as zf:
        return set(zf.namelist())


def _dist_info_text(wheel: Path, member: str) -> str:
    with zipfile.ZipFile(wheel) as zf:
        (name,) = [n for n in zf.namelist() if n.endswith(f".dist-info/{member}")]
        return zf.read(name).decode("utf-8")


def test_wheel_has_every_module(wheel_names: set[str]) -> None:
    expected = _source_files("*.py")
    assert "flexobs/__init__.py" in expected
    missing = sorted(set(expected) - wheel_names)
    assert not missing, f"modules missing from the wheel: {missing}"


def test_wheel_has_dataset_toml_files(wheel_names: set[str]) -> None:
    missing = sorted(set(_source_files("*.toml", "flexobs.datasets")) - wheel_names)
    assert not missing, f"data files missing from the wheel: {missing}"


def test_wheel_is_typed(wheel_names: set[str]) -> None:
    assert "flexobs/py.typed" in wheel_names


def test_wheel_holds_only_flexobs(wheel_names: set[str]) -> None:
    tops = {name.split("/", 1)[0] for name in wheel_names if ".dist-info/" not in name}
    assert tops == {"flexobs"}


def test_wheel_metadata(wheel: Path) -> None:
    meta = email.parser.Parser().parsestr(_dist_info_text(wheel, "METADATA"))
    assert meta["Name"] == "flexobs"
    assert meta["Version"] == flexobs.__version__
    assert meta["Requires-Python"] == ">=3.11"
    assert wheel.name.startswith(f"flexobs-{flexobs.__version__}-")


def test_wheel_declares_console_script(wheel: Path) -> None:
    entry_points = _dist_info_text(wheel, "entry_points.txt")
    lines = [line.replace(" ", "") for line in entry_points.splitlines()]
    section = lines.index("[console_scripts]")
    assert "flexobs=flexobs.experiments.cli:main" in lines[section + 1 :]
