"""``udesmc validate-model``: the rig model's physics-fidelity report.

The checks themselves live in :mod:`udesmc.rig.validate` (linearization,
frequency and step response, timestep convergence, the springs variant); this
runner writes their result as ``DIR/model_validation.json``,
``DIR/model_validation.md`` and ``DIR/model_validation_springs.png``, all or
nothing (:class:`udesmc.reports.ReportWriter`).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from udesmc.reports import ReportWriter, figure, locked_output
from udesmc.rig.validate import STEP_DURATION_S, STEP_VOLTS, TARGETS, ValidationResult, run_validation

__all__ = ["validate_model"]


def _markdown(r: dict, elapsed: float) -> str:
    fr, ks, ok, t = r["frequency_response"], r["spring_stiffness"], r["passed"], TARGETS
    mark = lambda b: "pass" if b else "FAIL"  # noqa: E731
    fmt_poles = lambda ps: ", ".join(f"{a:.4g}{b:+.4g}j" if b else f"{a:.4g}" for a, b in ps)  # noqa: E731
    lines = [
        "# Rig model validation",
        "",
        f"Model: `{r['model_path']}` (paper parameter set, RK4, timestep {r['timestep']} s). "
        "Command: `udesmc validate-model`. Methods: module docstring of `udesmc/rig/validate.py`.",
        "",
        "| check | measured | target | result |",
        "|---|---|---|---|",
        "| A, B from mjd_transitionFD (Euler, exact inverse) vs eq. (41): max relative error (non-zero entries) | "
        f"{r['max_relative_error']:.3g} | <= {t['max_relative_error']:g} | {mark(ok['max_relative_error'])} |",
        "| A, B of the RK4 step (finite differences of mj_step, matrix logarithm): max relative error | "
        f"{r['max_relative_error_rk4_logm']:.3g} | <= {t['max_relative_error']:g} | {mark(ok['max_relative_error'])} |",
        f"| frequency response V -> y, 0.1-50 Hz: max gain error | {fr['gain_error_db_max']:.3g} dB | "
        f"<= {t['gain_error_db_max']:g} dB | {mark(ok['gain_error_db_max'])} |",
        f"| frequency response V -> y, 0.1-50 Hz: max phase error | {fr['phase_error_deg_max']:.3g} deg | "
        f"<= {t['phase_error_deg_max']:g} deg | {mark(ok['phase_error_deg_max'])} |",
        f"| {STEP_VOLTS} V step, {STEP_DURATION_S} s, vs lsim: max relative error | "
        f"{r['step_response_max_error']:.3g} | <= {t['step_response_max_error']:g} | "
        f"{mark(ok['step_response_max_error'])} |",
        "| springs variant: stiffness at alpha = 0 vs closed-form Ks | "
        f"{ks['springs_model']:.6g} vs {ks['closed_form']:.6g} N m/rad ({ks['relative_error']:.2g}) | "
        f"<= {t['spring_stiffness_relative_error']:.0%} | {mark(ok['spring_stiffness'])} |",
        "",
        f"Poles, MuJoCo: {fmt_poles(r['poles_mujoco'])}  ",
        f"Poles, analytic: {fmt_poles(r['poles_analytic'])}",
        "",
        "## Timestep convergence",
        "",
        "| integrator | timestep (s) | A, B max rel. error | gain error (dB) | phase error (deg) | step error |",
        "|---|---|---|---|---|---|",
    ]
    for c in r["timestep_convergence"]:
        lines.append(
            f"| {c['integrator']} | {c['timestep']:g} | {c['max_relative_error']:.3g} | {c['gain_error_db_max']:.3g} | "
            f"{c['phase_error_deg_max']:.3g} | {c['step_response_max_error']:.3g} |"
        )
    q = ks["quanser_unscaled"]
    lines += [
        "",
        "## Springs variant",
        "",
        f"Rate and initial tension scaled by {ks['scale_applied']:.6f} so that Ks equals "
        f"K_stiff = {ks['closed_form']:.6g} N m/rad. "
        f"Unscaled Quanser springs: model {q['springs_model']:.6g} vs closed form {q['closed_form']:.6g} N m/rad "
        f"(relative error {q['relative_error']:.2g}). "
        f"At +30 deg the springs give {ks['torque_at_30deg']['springs_model']:.4g} N m, "
        f"the linear spring {ks['torque_at_30deg']['linear']:.4g} N m. Plot: `model_validation_springs.png`.",
        "",
        f"Run time {elapsed:.1f} s.",
        "",
    ]
    return "\n".join(lines)


def _spring_plot(result: ValidationResult):
    fig, ax = figure(1, 1, figsize=(6, 4))
    ax.plot(result.spring_degrees, result.spring_torque, label="springs (two tendons, Quanser geometry)")
    ax.plot(result.spring_degrees, result.linear_torque, "--", label="linear, K_stiff alpha")
    ax.set_xlabel("link deflection alpha (deg)")
    ax.set_ylabel("spring torque on the link (N m)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    return fig


def _config_report(config_file) -> tuple[dict, str]:
    """Run the linearisation check of a config's true plant (``--config``): the JSON document and its Markdown."""
    from udesmc.rig.validate import linear_check
    from udesmc.testbed import config as cfgmod
    from udesmc.testbed.scenario import model_options, true_parameters

    config = cfgmod.load_toml(config_file)
    result = linear_check(true_parameters(config), model_options(config))
    result["config"] = str(config_file)
    mark = "pass" if result["passed"] else "FAIL"
    text = "\n".join(
        [
            "# Rig model validation of a config's true plant",
            "",
            f"Config: `{config_file}` (the true plant: its parameter set, `[plant.parameters]` and uncertainty "
            "factors). Command: `udesmc validate-model --config FILE`.",
            "",
            "| check | measured | target | result |",
            "|---|---|---|---|",
            f"| A, B of the MuJoCo rig (mjd_transitionFD, Euler, exact inverse) vs eq. (41) of the same parameters | "
            f"{result['max_relative_error']:.3g} | <= {TARGETS['max_relative_error']:g} | {mark} |",
            f"| A, B of its {result['integrator']} step (matrix logarithm) vs eq. (41) | "
            f"{result['max_relative_error_logm']:.3g} | <= {TARGETS['max_relative_error']:g} | {mark} |",
            "",
        ]
    )
    return result, text


@locked_output
def validate_model(out: str | os.PathLike = "results", config_file=None) -> list[Path]:
    """Run the validation and write the JSON, Markdown and PNG files into ``out``; return their paths.

    With ``config_file``: the linearisation check of that config's true plant instead
    (``model_validation_config.json`` and ``.md``).
    """
    writer = ReportWriter(out)
    if config_file is not None:
        check, text = _config_report(config_file)
        writer.json("model_validation_config.json", check)
        writer.text("model_validation_config.md", text)
        return writer.commit()
    start = time.perf_counter()
    result = run_validation()
    elapsed = time.perf_counter() - start
    writer.json("model_validation.json", result.report)
    writer.text("model_validation.md", _markdown(result.report, elapsed))
    writer.figure("model_validation_springs.png", _spring_plot(result))
    return writer.commit()
