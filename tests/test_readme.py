"""The README's claims about `udesmc run`, its examples and its plugin, made from runs (pytest -m claims).

Each test runs what the README shows: the default `udesmc run` through :func:`udesmc.cli.main`, the
python-control example's code block as printed (its ``# ...`` comments are the claimed outputs), the example
plugin by its installed module name from a folder outside the checkout.
"""

from __future__ import annotations

import contextlib
import io
import json
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from udesmc import jit
from udesmc.cli import main
from udesmc.recording import read_recording_summary

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text(encoding="utf-8")


@pytest.fixture(scope="module")
def default_run(tmp_path_factory):
    """`udesmc run --out DIR`: the default 10 s scenario, as the quickstart runs it."""
    out = tmp_path_factory.mktemp("default_run") / "run"
    assert main(["run", "--out", str(out)]) == 0
    return out


@pytest.mark.claims
def test_the_default_run_writes_a_3_4_mb_recording_with_series_at_1000_hz_and_the_rig_at_60_hz(default_run):
    """README (quickstart): run.rrd is about 3.4 MB; the time series hold every 10th sample of the 10 kHz loop
    (run.record_rate_hz = 1000 Hz), the rig 60 Hz (every 166th: 60.24 Hz). Read back with Rerun's reader."""
    size = (default_run / "run.rrd").stat().st_size
    assert round(size / 1e6, 1) == 3.4, size
    summary = json.loads((default_run / "summary.json").read_text())
    assert summary["recording"]["bytes"] == size
    assert summary["recording"]["series_stride"] == 10 and summary["recording"]["series_rate_hz"] == 1000.0
    assert summary["recording"]["scene_stride"] == 166 and round(summary["recording"]["scene_rate_hz"]) == 60
    counts = read_recording_summary(default_run / "run.rrd")
    samples = 100_001  # 10 s at 0.1 ms, both ends
    assert counts["tracking/y"] == len(range(0, samples, 10)) and counts["rig/link"] == len(range(0, samples, 166))


@pytest.mark.claims
@pytest.mark.compiled
def test_the_compiled_loop_and_the_numpy_path_give_the_same_run_to_the_bit(tmp_path):
    """README (speed): the compiled loop's numbers are the numpy path's to the bit. `udesmc run` (1 s of the default
    scenario, 10 001 samples; its summary has the same metrics set, and the same ones None, as a 2 s run) once
    compiled (waiting for the compilation if another process holds it) and once with the compiled path off: every
    metric of summary.json and every recorded sample of tracking/y and control/voltage equal.
    (That the compiled body is really the one that ran is the kernel tests' job: they count its calls.)"""
    from udesmc.recording import read_scalars

    short = ["--set", "run.t_final=1"]
    assert main(["run", *short, "--out", str(tmp_path / "compiled")]) == 0
    with jit.disabled():
        assert main(["run", *short, "--out", str(tmp_path / "numpy")]) == 0
    runs = {k: json.loads((tmp_path / k / "summary.json").read_text()) for k in ("compiled", "numpy")}
    assert runs["compiled"]["metrics"] == runs["numpy"]["metrics"]
    for entity in ("tracking/y", "control/voltage"):
        a = read_scalars(tmp_path / "compiled" / "run.rrd", entity)
        b = read_scalars(tmp_path / "numpy" / "run.rrd", entity)
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])


def _python_blocks(text: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


@pytest.mark.claims
def test_the_python_control_example_prints_what_its_comments_say():
    """README (python-control): the example's code block, run as printed, prints the poles
    [-15.61, -6.31 +- 24.52j, 0], |y/V|(1 Hz) = -11.23 dB and eq. (47)'s row [0, -10011.1, -838.3, -28.2]."""
    pytest.importorskip("control")
    (block,) = [b for b in _python_blocks(README) if "import control as ct" in b]
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        exec(compile(block, "README.md", "exec"), {})  # noqa: S102 - the README's own example
    lines = printed.getvalue().splitlines()
    claimed = [m.group(1).strip() for m in re.finditer(r"^print\(.*#\s*(.+)$", block, flags=re.M)]
    assert len(lines) == len(claimed) == 3, (lines, claimed)
    pairs = re.findall(r"(-?\d+\.\d*)\s*([+-])\s*(\d+\.\d*)j", lines[0])  # numpy's "-15.61 +0.j  -6.31-24.52j ..."
    poles = np.array([complex(float(re_), float(sign + im)) for re_, sign, im in pairs])
    np.testing.assert_allclose(poles, [-15.61, -6.31 - 24.52j, -6.31 + 24.52j, 0.0], atol=5e-3)
    assert claimed[0] == "[-15.61, -6.31-24.52j, -6.31+24.52j, 0]"
    assert lines[1] == "|y/V|(1 Hz) = -11.23 dB" and claimed[1] == "-11.23 dB"
    row = [float(v) for v in lines[2].strip("[]").split()]
    assert row == [0.0, -10011.1, -838.3, -28.2] and claimed[2].startswith("eq. (47): [0, -10011.1, -838.3, -28.2]")


@pytest.mark.claims
def test_the_example_plugin_runs_by_its_installed_module_name_outside_a_checkout_and_has_25_lines(
    tmp_path, monkeypatch
):
    """README (bring your own controller): `experiments/controllers/pd.py` is a controller in 25 lines, installed
    with the package as `udesmc.experiments.controllers.pd:PD`: `udesmc run` finds it by that name from a folder
    that is not the checkout; the two spellings name the same class; pyproject's package list ships it."""
    from udesmc.control.registry import controller_class

    assert len((REPO / "experiments" / "controllers" / "pd.py").read_text().splitlines()) == 25
    packages = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]
    assert "udesmc.experiments.controllers" in packages
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    spec = "udesmc.experiments.controllers.pd:PD"
    sets = ["--set", f"controller.law={spec}", "--set", "run.t_final=0.5", "--set", "plant.engine=analytic"]
    assert main(["run", *sets, "--out", "r"]) == 0
    summary = json.loads((elsewhere / "r" / "summary.json").read_text())
    assert summary["config"]["controller"]["law"] == spec and summary["metrics"]["status"] == "stable"
    by_file = controller_class(str(REPO / "experiments" / "controllers" / "pd.py") + ":PD")
    assert controller_class(spec).step.__code__.co_code == by_file.step.__code__.co_code
    assert (
        f"--set controller.law={spec}" in README and "--set controller.law=experiments/controllers/pd.py:PD" in README
    )
