"""The installed package holds every subpackage of the source tree (a non-editable install lists them in pyproject)."""

import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _source_packages() -> set[str]:
    """Every folder with an ``__init__.py`` under udesmc/ and the folders pyproject maps into it, as dotted names."""
    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text())
    roots = {
        "udesmc": REPO / "udesmc",
        **{k: REPO / v for k, v in pyproject["tool"]["setuptools"]["package-dir"].items()},
    }
    found = set(roots) - {"udesmc"}  # a mapped folder is a package of data files (models/) or of modules
    for name, root in roots.items():
        for init in root.rglob("__init__.py"):
            rel = init.parent.relative_to(root)
            if "__pycache__" not in rel.parts:
                found.add(".".join([name, *rel.parts]))
    return found


def test_every_source_package_is_listed_in_pyproject_packages():
    listed = set(tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    missing = sorted(_source_packages() - listed)
    assert not missing, f"[tool.setuptools] packages lacks {missing}: a non-editable install would leave them out"


def test_every_package_listed_in_pyproject_exists():
    listed = set(tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    assert sorted(listed - _source_packages()) == []
