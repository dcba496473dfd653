"""The public API: ``udesmc.__all__``, an import that loads and changes nothing, one version, and a README
example that runs.

The environment tests run in a fresh interpreter (this process has imported numpy long ago).
"""

from __future__ import annotations

import ast
import importlib
import importlib.metadata
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import udesmc

REPO = Path(__file__).resolve().parents[1]
ROOT = Path(udesmc.__file__).resolve().parent

#: the names the API promises (issue 24), each with the module that defines it
PROMISED = {
    "TestbedConfig": "udesmc.testbed.config",
    "load_toml": "udesmc.testbed.config",
    "run_scenarios": "udesmc.testbed.scenario",
    "Controller": "udesmc.control.protocol",
    "ControllerContext": "udesmc.control.protocol",
    "Trajectory": "udesmc.simulation.trajectory",
    "RigParameters": "udesmc.rig.parameters",
    "ScenarioResult": "udesmc.testbed.results",
    "RunMetrics": "udesmc.testbed.results",
    "ChatterMetrics": "udesmc.testbed.results",
    "ResponseMetrics": "udesmc.testbed.results",
}


def _python(code: str, env: dict | None = None) -> str:
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


@pytest.mark.parametrize("name", sorted(PROMISED))
def test_udesmc_exports_the_promised_names(name):
    assert name in udesmc.__all__
    assert getattr(udesmc, name) is getattr(importlib.import_module(PROMISED[name]), name)


def test_every_name_of_udesmc_all_resolves():
    for name in udesmc.__all__:
        assert getattr(udesmc, name) is not None, name
    assert set(udesmc.__all__) <= set(dir(udesmc))
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        udesmc.nothing  # noqa: B018


def test_import_udesmc_leaves_the_environment_unchanged_and_loads_no_numpy():
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "NUMBA_OPT")}
    code = (
        "import os, sys, json; before = dict(os.environ); import udesmc; "
        "udesmc.__version__; dir(udesmc); "
        "print(json.dumps([dict(os.environ) == before, 'numpy' in sys.modules, 'OPENBLAS_NUM_THREADS' in os.environ]))"
    )
    assert json.loads(_python(code, env)) == [True, False, False]


def test_the_command_line_and_the_workers_make_the_process_settings():
    """``udesmc.cli.main`` (before it loads numpy) and the pool workers set OPENBLAS_NUM_THREADS and NUMBA_OPT;
    a value the user set wins."""
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "NUMBA_OPT")}
    code = (
        "import os, sys, json; from udesmc import cli; rc = cli.main(['run', '--set', 'controller.taux=1']); "
        "print(json.dumps([rc, os.environ.get('OPENBLAS_NUM_THREADS'), os.environ.get('NUMBA_OPT')]))"
    )
    assert json.loads(_python(code, env).splitlines()[-1]) == [2, "1", "1"]
    assert json.loads(_python(code, {**env, "OPENBLAS_NUM_THREADS": "4"}).splitlines()[-1]) == [2, "4", "1"]
    code = (
        "import os, json; from udesmc.parallel import new_pool; pool = new_pool(1); "
        "got = pool.submit(os.getenv, 'OPENBLAS_NUM_THREADS').result(); pool.shutdown(); print(json.dumps(got))"
    )
    assert json.loads(_python(code, env)) == "1"


def test_the_version_is_the_package_metadata_and_the_changelog_has_it():
    assert udesmc.__version__ == importlib.metadata.version("udesmc")
    pyproject = (REPO / "pyproject.toml").read_text()
    assert re.search(rf'^version = "{re.escape(udesmc.__version__)}"$', pyproject, re.M)
    versions = re.findall(r'^__version__ = "', (ROOT / "__init__.py").read_text(), re.M)
    assert versions == [], "the version is written only in pyproject.toml"
    changelog = (REPO / "CHANGELOG.md").read_text()
    assert re.search(rf"^## \[{re.escape(udesmc.__version__)}\] - \d{{4}}-\d{{2}}-\d{{2}}$", changelog, re.M)


def _readme_library_example() -> str:
    text = (REPO / "README.md").read_text()
    section = text.split("## Use it as a library", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    assert len(blocks) == 1
    return blocks[0]


def test_the_readme_library_example_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    exec(compile(_readme_library_example(), "README.md", "exec"), {"__name__": "readme_example"})
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 3 and lines[0].startswith("RMS(y - y_m) = ")
    status, f_ch = lines[1].split()
    assert status in ("stable", "chatters", "diverges") and (f_ch == "None") == (status != "chatters")
    rms = ast.literal_eval(lines[2])
    assert len(rms) == 2 and all(r > 0 for r in rms)


def _public_modules():
    for path in sorted(ROOT.rglob("*.py")):
        parts = path.relative_to(ROOT.parent).with_suffix("").parts
        if any(p.startswith("_") and p != "__init__" for p in parts):
            continue
        yield ".".join(parts[:-1] if parts[-1] == "__init__" else parts), path


@pytest.mark.parametrize("name, path", list(_public_modules()), ids=lambda v: v if isinstance(v, str) else "")
def test_every_public_module_defines_all_of_existing_names(name, path):
    tree = ast.parse(path.read_text())
    declared = [
        n for n in tree.body if isinstance(n, (ast.Assign, ast.AnnAssign)) and "__all__" in ast.unparse(n).split("=")[0]
    ]
    assert declared, f"{name} defines no __all__"
    if name == "udesmc.gym":
        pytest.importorskip("gymnasium")
    module = importlib.import_module(name)
    missing = [n for n in module.__all__ if not hasattr(module, n)]
    assert not missing, f"{name}.__all__ names what it does not define: {missing}"
