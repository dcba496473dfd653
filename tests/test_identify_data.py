"""udesmc identify: the record's checks (exit 2, one line, nothing written) and its readers."""

import math

import numpy as np
import pytest

from udesmc import cli
from udesmc.identify import data as datamod
from udesmc.identify import keys as keymod
from udesmc.identify import windows as winmod
from udesmc.identify.runner import default_base


def _rows(n=400, h=0.002):
    t = np.arange(n) * h
    return t, np.sin(7 * t), 0.3 * np.sin(3 * t), 0.02 * np.sin(11 * t)


def _write(path, header, columns):
    lines = [",".join(header)] + [",".join(repr(float(v)) for v in row) for row in zip(*columns, strict=False)]
    path.write_text("\n".join(lines) + "\n")
    return path


def _good(tmp_path, name="rec.csv", n=400):
    return _write(tmp_path / name, ["t", "voltage", "theta", "alpha"], _rows(n))


def _bad_time(kind):
    t, v, th, al = _rows()
    t = t.copy()
    if kind == "repeat":
        t[50] = t[49]
    elif kind == "back":
        t[50] = t[48]
    elif kind == "jitter":
        t[50:] += 0.0001  # one step 5 % long
    return t, v, th, al


CASES = {
    "repeated time": (
        lambda p: _write(p / "r.csv", ["t", "voltage", "theta", "alpha"], _bad_time("repeat")),
        [],
        "time repeats at row",
    ),
    "time going back": (
        lambda p: _write(p / "r.csv", ["t", "voltage", "theta", "alpha"], _bad_time("back")),
        [],
        "time goes back",
    ),
    "NaN": (
        lambda p: _write(
            p / "r.csv",
            ["t", "voltage", "theta", "alpha"],
            [*_rows()[:2], np.r_[_rows()[2][:9], math.nan, _rows()[2][10:]], _rows()[3]],
        ),
        [],
        "column 'theta' row 10 = nan",
    ),
    "inf": (
        lambda p: _write(
            p / "r.csv", ["t", "voltage", "theta", "alpha"], [_rows()[0], np.r_[math.inf, _rows()[1][1:]], *_rows()[2:]]
        ),
        [],
        "column 'voltage' row 1 = inf",
    ),
    "missing column": (
        lambda p: _write(p / "r.csv", ["t", "voltage", "theta"], _rows()[:3]),
        [],
        "column 'alpha' is missing",
    ),
    "too few samples": (lambda p: _good(p, n=99), [], "99 samples are not allowed; allowed: at least 100"),
    "non-uniform step": (
        lambda p: _write(p / "r.csv", ["t", "voltage", "theta", "alpha"], _bad_time("jitter")),
        [],
        "differs from the median step",
    ),
    "train span outside": (
        lambda p: _good(p),
        ["--train", "0:5"],
        "--train '0:5' is not allowed; allowed: a span inside the record",
    ),
    "validate span outside": (lambda p: _good(p), ["--validate=-1:0.5"], "--validate '-1:0.5' is not allowed"),
    "unknown fit key": (
        lambda p: _good(p),
        ["--fit", "plant.parameters.stiffness"],
        "did you mean 'plant.parameters.spring_stiffness'",
    ),
    "bad bounds": (lambda p: _good(p), ["--fit", "plant.parameters.spring_stiffness=2:1"], "LOW < HIGH"),
    "bad units": (lambda p: _good(p), ["--units", "grad"], "--units 'grad' is not allowed"),
    "window longer than span": (lambda p: _good(p), ["--window", "2"], "--window 2.0 is not allowed with --train"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_bad_record_or_argument_exits_2_with_one_line_and_writes_nothing(case, tmp_path, capfd):
    make, extra, needle = CASES[case]
    path = make(tmp_path)
    out = tmp_path / "out"
    rc = cli.main(["identify", str(path), *extra, "--out", str(out)])
    err = capfd.readouterr().err
    assert rc == 2, err
    assert len(err.strip().splitlines()) == 1, err
    assert needle in err, err
    assert not out.exists()


def test_validate_model_data_rejects_a_bad_record_in_one_line(tmp_path, capfd):
    path = _write(tmp_path / "r.csv", ["t", "voltage", "theta", "alpha"], _bad_time("repeat"))
    rc = cli.main(["validate-model", "--data", str(path)])
    err = capfd.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "time repeats" in err


def test_degrees_and_mapped_headers_read_as_radians(tmp_path):
    t, v, th, al = _rows()
    path = _write(
        tmp_path / "quarc.csv", ["Time", "Vm", "Servo (deg)", "Link (deg)"], [t, v, np.degrees(th), np.degrees(al)]
    )
    rec = datamod.read_csv(path, units="deg", columns="t=Time,voltage=Vm,theta=Servo (deg),alpha=Link (deg)")
    np.testing.assert_allclose(rec.theta, th, rtol=1e-12)
    np.testing.assert_allclose(rec.alpha, al, rtol=1e-12)
    assert rec.step == pytest.approx(0.002, rel=1e-12)


def test_savitzky_golay_velocity_of_a_cubic_is_exact():
    t = np.arange(500) * 0.002
    theta, alpha = 0.5 * t**3 - t, 0.1 * t**2
    rec = datamod.check_record(t, np.zeros_like(t), theta, alpha)
    sm = winmod.smooth(rec)
    np.testing.assert_allclose(sm.velocities[:, 0], 1.5 * t**2 - 1, atol=1e-9)
    np.testing.assert_allclose(sm.velocities[:, 1], 0.2 * t, atol=1e-9)


def test_windows_tile_the_span_without_overlap_and_start_at_quieter_samples_than_back_to_back():
    t = np.arange(2501) * 0.002
    v = np.where((t % 1.0) < 0.1, 5.0, 0.0)  # a pulse at every second: the back-to-back grid starts on it
    speed = np.zeros_like(t)
    for k in range(1, t.size):
        speed[k] = speed[k - 1] + 0.002 * (-28.0 * speed[k - 1] + 50.0 * v[k - 1])
    rec = datamod.check_record(t, v, np.cumsum(speed) * 0.002, 0.01 * np.sin(20 * t))
    score = winmod.quietness(rec, winmod.smooth(rec))
    placed = winmod.cut(rec, (0.0, 5.0), 1.0, "--train", score)
    grid = winmod.cut(rec, (0.0, 5.0), 1.0, "--train")
    assert np.all(np.diff(placed.starts) >= placed.length) and placed.starts[-1] + placed.length <= 2500
    assert score[placed.starts].sum() < 0.5 * score[grid.starts[: placed.count]].sum()


def test_fit_keys_default_to_the_issue_set_with_bounds_around_the_base_values():
    keys = keymod.parse_fit([], default_base())
    assert [k.key for k in keys] == list(keymod.DEFAULT_FIT)
    for k in keys:
        assert k.low <= k.initial <= k.high
    friction = next(k for k in keys if k.key == "plant.coulomb_friction")
    assert friction.initial == 0.0  # no friction in the base rig: the baseline is the base rig
    custom = keymod.parse_fit(["plant.parameters.spring_stiffness=1:2", "record.alpha_offset"], default_base())
    assert (custom[0].low, custom[0].high) == (1.0, 2.0) and custom[1].initial == 0.0
