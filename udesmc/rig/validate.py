"""Physics-fidelity checks of the MuJoCo rig against the paper's model (numerics only, no files).

:func:`run_validation` runs every check and returns a :class:`ValidationResult`;
the ``udesmc validate-model`` command writes it as a report. Methods:

* **Linearization** (:func:`linearize`). ``mujoco.mjd_transitionFD`` (centred
  differences) at rest on the model with the semi-implicit Euler integrator, whose
  step has an exact inverse: this gives A, B of the model's physics with no
  truncation error. MuJoCo 4.0.1's mjd_transitionFD rejects RK4, so the RK4 step
  itself is differentiated by centred differences of ``mj_step`` and converted with
  the matrix logarithm (zero-order hold: ``expm([[A, B], [0, 0]] dt) = [[A_d, B_d],
  [0, 1]]``); RK4 matches the exponential to O((|A| dt)^5). Both must meet the target.
* **Frequency response** V -> y = theta + alpha, 0.1-50 Hz, by sine dwell: from rest,
  V = a sin(w t) sampled at the midpoint of each physics step (so the zero-order hold
  adds no phase lag; its fundamental is sinc(w dt/2) sin(w t), divided out). After
  2 s (the slowest pole, -6.31, has decayed by e^-12.6) y is fitted over whole periods
  by least squares on [1, t, sin wt, cos wt]: the constant and the ramp absorb the pure
  integrator, the sine and cosine give the response.
* **Step response**: 0.1 V from rest for 2 s against ``scipy.signal.lsim`` of the
  analytic model; the error is the largest |x_mujoco - x_lsim| over the run, relative
  to max |x_lsim|, worst over the four states.
* **Timestep convergence** of the three measures above at 2, 1, 0.5, 0.25 ms (RK4), and
  at 0.5 ms with the first-order ``implicitfast`` for comparison.
* **Springs variant**: stiffness at alpha = 0 by a centred difference of the spring
  torque (qfrc_passive on alpha) against Quanser's closed-form Ks, and the
  torque-deflection curve to +-30 deg beside the linear one (PNG).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import mujoco
import numpy as np
from scipy import linalg, signal

from udesmc.errors import ConfigError
from udesmc.rig import analytic
from udesmc.rig.builder import build_model, build_scene_spec, model_directory, spring_geometry
from udesmc.rig.parameters import RigParameters

__all__ = [
    "CONVERGENCE_TIMESTEPS",
    "FREQUENCIES_HZ",
    "SETTLE_S",
    "STEP_DURATION_S",
    "STEP_VOLTS",
    "TARGETS",
    "ValidationResult",
    "frequency_errors",
    "linearize",
    "load_validated_model",
    "max_relative_error",
    "measure_frequency_response",
    "run_validation",
    "spring_curve",
    "springs_stiffness",
    "step_response_error",
]

TARGETS = {
    "max_relative_error": 1e-3,
    "gain_error_db_max": 0.1,
    "phase_error_deg_max": 1.0,
    "step_response_max_error": 1e-3,
    "spring_stiffness_relative_error": 1e-2,
}
FREQUENCIES_HZ = tuple(float(f) for f in np.geomspace(0.1, 50.0, 15))
CONVERGENCE_TIMESTEPS = (0.002, 0.001, 0.0005, 0.00025)
SETTLE_S = 2.0
STEP_VOLTS = 0.1
STEP_DURATION_S = 2.0


def load_validated_model() -> tuple[mujoco.MjModel, str]:
    """Return the compiled ``models/rotflex/scene.xml`` and its path relative to the repository.

    Falls back to the builder's scene (same numbers; see tests/model) when the
    XML folder is not available, e.g. in a wheel without the models folder.
    """
    try:
        folder = model_directory()
    except FileNotFoundError:
        return build_scene_spec().compile(), "udesmc.rig.builder.build_scene_spec()"
    path = folder / "scene.xml"
    root = folder.parents[1]
    return mujoco.MjModel.from_xml_path(str(path)), path.relative_to(root).as_posix()


def _rest_data(model: mujoco.MjModel) -> mujoco.MjData:
    data = mujoco.MjData(model)
    if model.nkey:
        mujoco.mj_resetDataKeyframe(model, data, model.key("rest").id)
    mujoco.mj_forward(model, data)
    return data


def _step_fd(model: mujoco.MjModel, eps: float) -> tuple[np.ndarray, np.ndarray]:
    """Centred finite differences of one ``mj_step`` at rest (for RK4, which mjd_transitionFD rejects)."""
    base = _rest_data(model)
    nx = 2 * model.nv
    x0 = np.concatenate([base.qpos, base.qvel])
    u0 = base.ctrl.copy()

    def step(x, u):
        d = mujoco.MjData(model)
        d.qpos[:], d.qvel[:], d.ctrl[:] = x[: model.nv], x[model.nv :], u
        mujoco.mj_step(model, d)
        return np.concatenate([d.qpos, d.qvel])

    Ad = np.zeros((nx, nx))
    Bd = np.zeros((nx, model.nu))
    for j in range(nx):
        e = np.zeros(nx)
        e[j] = eps
        Ad[:, j] = (step(x0 + e, u0) - step(x0 - e, u0)) / (2 * eps)
    for j in range(model.nu):
        e = np.zeros(model.nu)
        e[j] = eps
        Bd[:, j] = (step(x0, u0 + e) - step(x0, u0 - e)) / (2 * eps)
    return Ad, Bd


def linearize(model: mujoco.MjModel, method: str = "euler-inverse", eps: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Return continuous-time (A, B) at rest, state [theta, alpha, theta', alpha'], input ``motor``.

    Parameters
    ----------
    method : {"euler-inverse", "logm"}
        ``"euler-inverse"`` (default): ``mjd_transitionFD`` on a copy of the model
        with the semi-implicit Euler integrator and ``eulerdamp`` disabled, whose
        step is exactly v+ = v + dt (A_vq q + A_vv v + B_v u), q+ = q + dt v+; so
        A_vq = A_d[v, q]/dt, A_vv = (A_d[v, v] - I)/dt, B_v = B_d[v]/dt with no
        truncation error: this checks the model's forces and mass matrix.
        ``"logm"``: the discrete step of the model's own integrator (mjd_transitionFD,
        or centred differences of ``mj_step`` for RK4, which mjd_transitionFD does
        not support in MuJoCo 4.0.1), converted by the matrix logarithm of
        [[A_d, B_d], [0, I]] divided by dt (zero-order hold): this also measures
        the integrator's error.
    Only for models without actuator state (na = 0).
    """
    nv, nu = model.nv, model.nu
    nx = 2 * nv
    if method == "euler-inverse":
        m = copy.copy(model)
        m.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
        m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_EULERDAMP
        Ad = np.zeros((nx, nx))
        Bd = np.zeros((nx, nu))
        mujoco.mjd_transitionFD(m, _rest_data(m), eps, True, Ad, Bd, None, None)
        dt = m.opt.timestep
        A = np.zeros((nx, nx))
        A[:nv, nv:] = np.eye(nv)
        A[nv:, :nv] = Ad[nv:, :nv] / dt
        A[nv:, nv:] = (Ad[nv:, nv:] - np.eye(nv)) / dt
        return A, np.vstack([np.zeros((nv, nu)), Bd[nv:] / dt])
    if method != "logm":
        raise ValueError(f"method = {method!r}; allowed: 'euler-inverse', 'logm'")
    if model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4:
        Ad, Bd = _step_fd(model, eps)
    else:
        Ad = np.zeros((nx, nx))
        Bd = np.zeros((nx, nu))
        mujoco.mjd_transitionFD(model, _rest_data(model), eps, True, Ad, Bd, None, None)
    aug = np.zeros((nx + nu, nx + nu))
    aug[:nx, :nx] = Ad
    aug[:nx, nx:] = Bd
    aug[nx:, nx:] = np.eye(nu)
    cont = np.real(linalg.logm(aug)) / model.opt.timestep
    return cont[:nx, :nx], cont[:nx, nx:]


def max_relative_error(A, B, A_ref, B_ref) -> float:
    """Largest |X - X_ref| / |X_ref| over the non-zero entries of A_ref and B_ref."""
    got = np.concatenate([np.ravel(A), np.ravel(B)])
    ref = np.concatenate([np.ravel(A_ref), np.ravel(B_ref)])
    nz = ref != 0
    return float(np.max(np.abs(got[nz] - ref[nz]) / np.abs(ref[nz])))


def _addresses(model: mujoco.MjModel) -> tuple[int, int, int, int, int]:
    """Return the qpos addresses of theta and alpha, their dof addresses, and the motor's ctrl index."""
    theta, alpha = model.joint("theta"), model.joint("alpha")
    return (
        int(theta.qposadr[0]),
        int(alpha.qposadr[0]),
        int(theta.dofadr[0]),
        int(alpha.dofadr[0]),
        int(model.actuator("motor").id),
    )


def measure_frequency_response(model: mujoco.MjModel, freqs_hz, amplitude: float = 1.0) -> np.ndarray:
    """Return the complex response V -> y at ``freqs_hz`` measured by sine dwell (module docstring)."""
    dt = model.opt.timestep
    data = mujoco.MjData(model)
    # the loop reads and writes data's arrays by index (no lookup by name per step); y = theta + alpha
    q_theta, q_alpha, _, _, motor = _addresses(model)
    qpos, ctrl = data.qpos, data.ctrl
    out = np.empty(len(freqs_hz), dtype=complex)
    for i, f in enumerate(freqs_hz):
        w = 2 * math.pi * f
        period = 1.0 / f
        n_periods = max(1, math.ceil(1.0 / period))
        n_settle = int(round(SETTLE_S / dt))
        n_fit = int(round(n_periods * period / dt))
        mujoco.mj_resetData(model, data)
        y = np.empty(n_settle + n_fit + 1)
        y[0] = qpos[q_theta] + qpos[q_alpha]
        for k in range(n_settle + n_fit):
            ctrl[motor] = amplitude * math.sin(w * (k + 0.5) * dt)
            mujoco.mj_step(model, data)
            y[k + 1] = qpos[q_theta] + qpos[q_alpha]
        t = np.arange(n_settle, n_settle + n_fit + 1) * dt
        basis = np.column_stack([np.ones_like(t), t - t[0], np.sin(w * t), np.cos(w * t)])
        coef, *_ = np.linalg.lstsq(basis, y[n_settle:], rcond=None)
        zoh = np.sinc(w * dt / 2 / math.pi)  # numpy sinc(x) = sin(pi x)/(pi x)
        out[i] = (coef[2] + 1j * coef[3]) / (amplitude * zoh)
    return out


def frequency_errors(measured: np.ndarray, freqs_hz, params: RigParameters) -> tuple[np.ndarray, np.ndarray]:
    """Return gain error (dB) and phase error (deg) of ``measured`` against the analytic V -> y."""
    tf = analytic.voltage_to_link_angle(params)
    ref = tf(1j * 2 * math.pi * np.asarray(freqs_hz))
    ratio = measured / ref
    return 20 * np.log10(np.abs(ratio)), np.degrees(np.angle(ratio))


def step_response_error(
    model: mujoco.MjModel, params: RigParameters, volts: float = STEP_VOLTS, duration: float = STEP_DURATION_S
) -> tuple[float, dict]:
    """Return the relative step-response error (module docstring) and the trajectories."""
    dt = model.opt.timestep
    n = int(round(duration / dt))
    data = mujoco.MjData(model)
    q_theta, q_alpha, v_theta, v_alpha, motor = _addresses(model)
    qpos, qvel = data.qpos, data.qvel
    x = np.empty((n + 1, 4))
    x[0] = 0.0
    data.ctrl[motor] = volts
    for k in range(n):
        mujoco.mj_step(model, data)
        x[k + 1] = (qpos[q_theta], qpos[q_alpha], qvel[v_theta], qvel[v_alpha])
    A, B = analytic.theta_alpha_model(params)
    t = np.arange(n + 1) * dt
    _, _, x_ref = signal.lsim((A, B, np.eye(4), np.zeros((4, 1))), np.full(n + 1, volts), t)
    rel = np.max(np.abs(x - x_ref), axis=0) / np.max(np.abs(x_ref), axis=0)
    return float(rel.max()), {"t": t, "x": x, "x_ref": x_ref, "per_state": rel}


def spring_curve(params: RigParameters, degrees: np.ndarray, match_stiffness: bool = True) -> np.ndarray:
    """Return the springs-variant torque on alpha (N m) at the given deflections (deg), theta = 0."""
    model = build_model(params, spring="springs", springs_match_stiffness=match_stiffness)
    data = mujoco.MjData(model)
    torque = np.empty(len(degrees))
    for i, a in enumerate(np.radians(degrees)):
        data.joint("alpha").qpos[0] = a
        mujoco.mj_forward(model, data)
        torque[i] = data.joint("alpha").qfrc_passive[0]
    return torque


def springs_stiffness(params: RigParameters, match_stiffness: bool = True, h: float = 1e-5) -> float:
    """Return the springs-variant stiffness at alpha = 0 by a centred difference, N m/rad."""
    tau = spring_curve(params, np.degrees([-h, h]), match_stiffness)
    return float(-(tau[1] - tau[0]) / (2 * h))


@dataclass(frozen=True)
class ValidationResult:
    """Everything :func:`run_validation` measured (``report`` is the JSON document)."""

    report: dict
    spring_degrees: np.ndarray
    spring_torque: np.ndarray
    linear_torque: np.ndarray


def run_validation(
    params: RigParameters | None = None, freqs_hz=FREQUENCIES_HZ, timesteps=CONVERGENCE_TIMESTEPS
) -> ValidationResult:
    """Run every check and return the results (no files written).

    The model checked is ``models/rotflex/scene.xml``, which holds the paper set;
    ``params`` must therefore be the paper set (None).
    """
    p = params if params is not None else RigParameters.paper()
    if p != RigParameters.paper():
        raise ConfigError(
            "params is not the paper set; allowed: None or RigParameters.paper() "
            "(the validated scene.xml holds the paper set)"
        )
    model, model_path = load_validated_model()
    A_an, B_an = analytic.theta_alpha_model(p)
    A_mj, B_mj = linearize(model)
    err = max_relative_error(A_mj, B_mj, A_an, B_an)
    A_rk, B_rk = linearize(model, "logm")
    err_rk = max_relative_error(A_rk, B_rk, A_an, B_an)
    poles_mj = np.linalg.eigvals(A_mj)
    poles_an = analytic.voltage_to_link_angle(p).poles

    measured = measure_frequency_response(model, freqs_hz)
    gain_db, phase_deg = frequency_errors(measured, freqs_hz, p)
    step_err, _ = step_response_error(model, p)

    convergence = []
    coarse_index = [*range(0, len(freqs_hz), max(1, len(freqs_hz) // 5)), len(freqs_hz) - 1]
    coarse_freqs = tuple(freqs_hz[i] for i in coarse_index)
    for integrator, dt in [("RK4", dt) for dt in timesteps] + [("implicitfast", 0.0005)]:
        if integrator == "RK4" and model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4 and dt == model.opt.timestep:
            # the validated model itself (same file, integrator and step): its measures above are the same runs'
            rel, response, step = err_rk, measured[coarse_index], step_err
        else:
            m = (
                mujoco.MjModel.from_xml_path(str(model_directory() / "scene.xml"))
                if model_path.endswith(".xml")
                else build_scene_spec().compile()
            )
            m.opt.timestep = dt
            m.opt.integrator = {
                "RK4": mujoco.mjtIntegrator.mjINT_RK4,
                "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
            }[integrator]
            rel = max_relative_error(*linearize(m, "logm"), A_an, B_an)
            response, step = measure_frequency_response(m, coarse_freqs), step_response_error(m, p)[0]
        g, ph = frequency_errors(response, coarse_freqs, p)
        convergence.append(
            {
                "integrator": integrator,
                "timestep": dt,
                "max_relative_error": rel,
                "gain_error_db_max": float(np.max(np.abs(g))),
                "phase_error_deg_max": float(np.max(np.abs(ph))),
                "step_response_max_error": step,
            }
        )

    geometry = spring_geometry(p, True)
    k_model = springs_stiffness(p, True)
    k_closed = geometry["closed_form_stiffness"]
    k_raw_model = springs_stiffness(p, False)
    k_raw_closed = p.closed_form_spring_stiffness
    degrees = np.linspace(-30, 30, 121)
    spring_torque = spring_curve(p, degrees, True)
    linear_torque = -p.spring_stiffness * np.radians(degrees)

    report = {
        "model_path": model_path,
        "state": list(analytic.STATE),
        "A_mujoco": A_mj.tolist(),
        "B_mujoco": B_mj.tolist(),
        "A_analytic": A_an.tolist(),
        "B_analytic": B_an.tolist(),
        "max_relative_error": err,
        "linearization": "mjd_transitionFD with semi-implicit Euler (eulerdamp off), exact inverse of its step",
        "max_relative_error_rk4_logm": err_rk,
        "poles_mujoco": _complex_list(_sorted_poles(poles_mj)),
        "poles_analytic": _complex_list(_sorted_poles(poles_an)),
        "frequency_response": {
            "freq_hz": list(freqs_hz),
            "gain_error_db_max": float(np.max(np.abs(gain_db))),
            "phase_error_deg_max": float(np.max(np.abs(phase_deg))),
            "gain_error_db": gain_db.tolist(),
            "phase_error_deg": phase_deg.tolist(),
            "gain_db_analytic": (20 * np.log10(np.abs(measured / 10 ** (gain_db / 20)))).tolist(),
            "method": "sine dwell, midpoint-sampled ZOH input, least-squares fit on [1, t, sin, cos] after 2 s",
        },
        "step_response_max_error": step_err,
        "step_response": {
            "volts": STEP_VOLTS,
            "duration_s": STEP_DURATION_S,
            "error": "max |x - x_lsim| / max |x_lsim|, worst state",
        },
        "timestep_convergence": convergence,
        "spring_stiffness": {
            "closed_form": k_closed,
            "springs_model": k_model,
            "relative_error": abs(k_model - k_closed) / k_closed,
            "quanser_unscaled": {
                "closed_form": k_raw_closed,
                "springs_model": k_raw_model,
                "relative_error": abs(k_raw_model - k_raw_closed) / k_raw_closed,
            },
            "scale_applied": geometry["scale"],
            "torque_at_30deg": {"springs_model": float(spring_torque[-1]), "linear": float(linear_torque[-1])},
        },
        "timestep": model.opt.timestep,
        "integrator": "RK4",
        "parameters": "paper",
        "targets": TARGETS,
    }
    report["passed"] = _passed(report)
    return ValidationResult(report, degrees, spring_torque, linear_torque)


def _sorted_poles(poles):
    poles = np.asarray(poles, dtype=complex)
    return poles[np.lexsort((poles.imag, -poles.real))]


def _complex_list(values):
    return [[float(v.real), float(v.imag)] for v in values]


def _passed(report: dict) -> dict:
    fr = report["frequency_response"]
    return {
        "max_relative_error": max(report["max_relative_error"], report["max_relative_error_rk4_logm"])
        <= TARGETS["max_relative_error"],
        "gain_error_db_max": fr["gain_error_db_max"] <= TARGETS["gain_error_db_max"],
        "phase_error_deg_max": fr["phase_error_deg_max"] <= TARGETS["phase_error_deg_max"],
        "step_response_max_error": report["step_response_max_error"] <= TARGETS["step_response_max_error"],
        "spring_stiffness": report["spring_stiffness"]["relative_error"] <= TARGETS["spring_stiffness_relative_error"],
    }


def linear_check(params: RigParameters, options) -> dict:
    """Return A, B of the MuJoCo rig built from ``params`` against eq. (41) of the same parameters.

    The rig is built with the step and integrator of ``options`` and its linear physics only: every
    registered effect at its default (linear spring, no friction, no delay, no inductance, no current
    limit: the effects eq. (41) does not have), and linearised both ways of :func:`linearize`. For
    ``udesmc validate-model --config``: a non-default parameter set (``[plant.parameters]``,
    uncertainty factors) reaches both engines alike.
    """
    import dataclasses

    from udesmc.rig.options import ModelOptions

    linear = ModelOptions(timestep=options.timestep, integrator=options.integrator)
    model = build_model(params, linear)
    A_an, B_an = analytic.theta_alpha_model(params)
    A_mj, B_mj = linearize(model)
    A_rk, B_rk = linearize(model, "logm")
    err, err_logm = max_relative_error(A_mj, B_mj, A_an, B_an), max_relative_error(A_rk, B_rk, A_an, B_an)
    return {
        "parameters": dataclasses.asdict(params),
        "A_mujoco": A_mj.tolist(),
        "B_mujoco": B_mj.tolist(),
        "A_analytic": A_an.tolist(),
        "B_analytic": B_an.tolist(),
        "max_relative_error": err,
        "max_relative_error_logm": err_logm,
        "integrator": linear.integrator,
        "timestep": linear.timestep,
        "passed": max(err, err_logm) <= TARGETS["max_relative_error"],
    }
