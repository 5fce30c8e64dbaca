"""The folders backbones/, plugins/ and recipes/ install inside the geoadapt namespace, and nothing else does."""

import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
MAPPED = {"geoadapt": "geoadapt", "geoadapt.backbones": "backbones", "geoadapt.plugins": "plugins",
          "geoadapt.recipes": "recipes"}


def _source_packages():
    """Every package of the source tree, as a dotted name inside geoadapt."""
    found = set()
    for prefix, folder in MAPPED.items():
        for init in (REPO_ROOT / folder).rglob("__init__.py"):
            relative = init.parent.relative_to(REPO_ROOT / folder).parts
            found.add(".".join((prefix, *relative)))
    return found


def test_every_source_package_is_listed_in_pyproject():
    config = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert config["package-dir"] == MAPPED
    listed = set(config["packages"])
    assert _source_packages() - listed == set(), "add these packages to [tool.setuptools] packages"
    assert listed - _source_packages() == set(), "pyproject lists packages that have no __init__.py"


def test_mapped_folders_have_no_top_level_conftest():
    assert not (REPO_ROOT / "conftest.py").exists(), "a root conftest.py would shadow the installed package"


def test_wheel_holds_only_the_geoadapt_namespace(tmp_path):
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path), str(REPO_ROOT)],
                   check=True, capture_output=True)
    (wheel,) = tmp_path.glob("geoadapt-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    top_level = {name.split("/")[0] for name in names}
    assert top_level == {"geoadapt", f"{wheel.name.split('-')[0]}-{wheel.name.split('-')[1]}.dist-info"}
    for required in ("geoadapt/backbones/__init__.py", "geoadapt/plugins/__init__.py",
                     "geoadapt/recipes/colonadapter.yaml", "geoadapt/backbones/dust3r/weights/dust3r_mini.safetensors"):
        assert required in names
    missing = {p for p in _source_packages() if p.replace(".", "/") + "/__init__.py" not in names}
    assert missing == set(), "packages missing from the wheel"
    recipes = {Path(n).name for n in names if n.startswith("geoadapt/recipes/") and n.endswith(".yaml")}
    assert recipes == {p.name for p in (REPO_ROOT / "recipes").glob("*.yaml")}


@pytest.mark.parametrize("cwd", ["outside", "repo_root"])
def test_installed_package_imports_mapped_modules(cwd, tmp_path):
    """From outside the repo, and from its root (where the source tree shadows the install)."""
    code = ("import geoadapt, geoadapt.backbones, geoadapt.plugins, geoadapt.recipes; "
            "print(geoadapt.backbones.__file__); print(len(geoadapt.list_recipes()))")
    result = subprocess.run([sys.executable, "-c", code], cwd=tmp_path if cwd == "outside" else REPO_ROOT,
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    backbones_file, recipe_count = result.stdout.split()
    assert Path(backbones_file).resolve() == (REPO_ROOT / "backbones" / "__init__.py").resolve()
    assert int(recipe_count) >= 1
