"""`udesmc validate-model` writes its three files and its report meets the model targets
(A/B and step response within 1e-3, gain within 0.1 dB, phase within 1 deg, spring stiffness
within 1 %)."""

import itertools
import json

import numpy as np
import pytest

from udesmc.cli import main
from udesmc.rig import analytic
from udesmc.rig.parameters import RigParameters
from udesmc.rig.validate import TARGETS

REQUIRED = [
    "model_path",
    "state",
    "A_mujoco",
    "B_mujoco",
    "A_analytic",
    "B_analytic",
    "max_relative_error",
    "poles_mujoco",
    "poles_analytic",
    "frequency_response",
    "step_response_max_error",
    "spring_stiffness",
]


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("validation")
    assert main(["validate-model", "--out", str(out)]) == 0
    for name in ("model_validation.json", "model_validation.md", "model_validation_springs.png"):
        assert (out / name).is_file(), name
    assert not list(out.glob(".*.partial")), "temporary files left behind"
    return json.loads((out / "model_validation.json").read_text()), (out / "model_validation.md").read_text()


def test_report_has_the_required_keys_state_order_and_frequency_range(report):
    r, _ = report
    for key in REQUIRED:
        assert key in r, key
    assert r["model_path"] == "models/rotflex/scene.xml"
    assert r["state"] == ["theta", "alpha", "theta_dot", "alpha_dot"]
    assert set(r["frequency_response"]) >= {"freq_hz", "gain_error_db_max", "phase_error_deg_max"}
    assert set(r["spring_stiffness"]) >= {"closed_form", "springs_model", "relative_error"}
    assert min(r["frequency_response"]["freq_hz"]) == pytest.approx(0.1)
    assert max(r["frequency_response"]["freq_hz"]) == pytest.approx(50.0)


def _relative_error(got, ref) -> float:
    """Largest |X - X_ref| / |X_ref| over the non-zero entries of X_ref (written here, not udesmc's)."""
    got, ref = np.ravel(np.asarray(got, float)), np.ravel(np.asarray(ref, float))
    nz = ref != 0
    return float(np.max(np.abs(got[nz] - ref[nz]) / np.abs(ref[nz])))


def test_targets_hold_recomputed_from_the_reports_raw_data(report):
    """A/B <= 1e-3 relative, gain <= 0.1 dB, phase <= 1 deg, step response <= 1e-3, spring stiffness of the
    two-spring model within 1 %. Each error is recomputed here from the report's raw data (the A and B
    matrices, the per-frequency gain and phase errors, the two stiffnesses), compared with the figure the report
    states, and the report's pass flags with the verdicts of the recomputed errors against the targets (pinned
    here; TARGETS must be the same numbers)."""
    r, md = report
    pinned = {
        "max_relative_error": 1e-3,
        "gain_error_db_max": 0.1,
        "phase_error_deg_max": 1.0,
        "step_response_max_error": 1e-3,
        "spring_stiffness_relative_error": 1e-2,
    }
    assert TARGETS == pinned
    ab = _relative_error(
        np.concatenate([np.ravel(r["A_mujoco"]), np.ravel(r["B_mujoco"])]),
        np.concatenate([np.ravel(r["A_analytic"]), np.ravel(r["B_analytic"])]),
    )
    assert ab == pytest.approx(r["max_relative_error"], rel=1e-9, abs=1e-18)
    A_ref, B_ref = analytic.theta_alpha_model(RigParameters.paper())  # the report's analytic model is eq. (41)
    np.testing.assert_allclose(r["A_analytic"], A_ref, rtol=1e-14)
    np.testing.assert_allclose(r["B_analytic"], B_ref, rtol=1e-14)
    fr = r["frequency_response"]
    gain = float(np.max(np.abs(fr["gain_error_db"])))
    phase = float(np.max(np.abs(fr["phase_error_deg"])))
    assert len(fr["gain_error_db"]) == len(fr["phase_error_deg"]) == len(fr["freq_hz"])
    assert gain == fr["gain_error_db_max"] and phase == fr["phase_error_deg_max"]
    springs = r["spring_stiffness"]
    spring = abs(springs["springs_model"] - springs["closed_form"]) / springs["closed_form"]
    raw = springs["quanser_unscaled"]
    raw_err = abs(raw["springs_model"] - raw["closed_form"]) / raw["closed_form"]
    assert spring == pytest.approx(springs["relative_error"], rel=1e-9) and raw_err == pytest.approx(
        raw["relative_error"], rel=1e-9
    )
    verdicts = {
        "max_relative_error": max(ab, r["max_relative_error_rk4_logm"]) <= pinned["max_relative_error"],
        "gain_error_db_max": gain <= pinned["gain_error_db_max"],
        "phase_error_deg_max": phase <= pinned["phase_error_deg_max"],
        "step_response_max_error": r["step_response_max_error"] <= pinned["step_response_max_error"],
        "spring_stiffness": spring <= pinned["spring_stiffness_relative_error"],
    }
    assert r["passed"] == verdicts
    assert all(verdicts.values()) and raw_err <= 1e-2
    assert "FAIL" not in md


def test_poles_agree(report):
    """The MuJoCo linearization's poles equal the analytic model's within 1e-6 (absolute, 1/s), and each list is
    the eigenvalues of its A matrix in the report (recomputed here, sorted the same way)."""
    r, _ = report
    np.testing.assert_allclose(np.array(r["poles_mujoco"]), np.array(r["poles_analytic"]), atol=1e-6)
    for name in ("mujoco", "analytic"):
        eig = np.linalg.eigvals(np.array(r[f"A_{name}"]))
        eig = eig[np.lexsort((eig.imag, -eig.real))]
        np.testing.assert_allclose(np.array(r[f"poles_{name}"]), np.column_stack([eig.real, eig.imag]), atol=1e-9)


def test_rk4_converges_with_timestep(report):
    """Halving the RK4 step shrinks the linearization error (4th order: ~16x)."""
    conv = [c for c in report[0]["timestep_convergence"] if c["integrator"] == "RK4"]
    errors = [c["max_relative_error"] for c in sorted(conv, key=lambda c: -c["timestep"])]
    assert all(b < a / 8 for a, b in itertools.pairwise(errors)), errors
