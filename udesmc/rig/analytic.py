"""The paper's linear model of the flexible joint (Sec. 6, eq. 41-47) from :class:`RigParameters`.

Three coordinate systems:

* theta-alpha, ``x = [theta, alpha, theta', alpha']`` (eq. 41), the MuJoCo
  joint coordinates: :func:`theta_alpha_model`;
* the paper's ``x = [y, y', theta, theta']`` of eq. (44), ``y = theta + alpha``:
  :func:`paper_coordinates_model`;
* the phase-variable form ``z = [y, y', y'', y''']`` of eq. (46)-(47):
  :func:`phase_variable_model`, with ``z = T x`` (:func:`phase_variable_transform`).

:func:`state_space` returns the theta-alpha or the phase-variable model as a
python-control ``StateSpace`` with named signals (optional extra ``udesmc[control]``).

No mujoco import here: this is the reference the MuJoCo plant is checked against.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from udesmc.errors import choice
from udesmc.rig.parameters import RigParameters

__all__ = [
    "COORDINATES",
    "PHASE_STATE",
    "PRINTED_PHASE_VARIABLE_A_ROW",
    "PRINTED_PHASE_VARIABLE_GAIN",
    "STATE",
    "TransferFunction",
    "mass_matrix",
    "paper_coordinates_model",
    "phase_variable_model",
    "phase_variable_transform",
    "state_space",
    "theta_alpha_model",
    "voltage_to_link_angle",
]

STATE = ("theta", "alpha", "theta_dot", "alpha_dot")
"""Names of the theta-alpha state, in order (rad, rad, rad/s, rad/s)."""

PHASE_STATE = ("y", "y_dot", "y_ddot", "y_dddot")
"""Names of the phase-variable state z = [y, y', y'', y'''] (rad, rad/s, rad/s^2, rad/s^3)."""

COORDINATES = ("theta_alpha", "phase")
"""The coordinates :func:`state_space` offers."""

PRINTED_PHASE_VARIABLE_A_ROW = (0.0, -10007.0, -837.0, -28.0)
PRINTED_PHASE_VARIABLE_GAIN = 10007.0


def _p(params: RigParameters | None) -> RigParameters:
    return params if params is not None else RigParameters.paper()


def mass_matrix(params: RigParameters | None = None) -> np.ndarray:
    """Return the joint-space mass matrix in (theta, alpha), kg m^2.

    ``M = [[J_eq + J_arm, J_arm], [J_arm, J_arm]]``: the chassis (J_eq) turns
    with theta, the link (J_arm about its pivot, on the same axis) with
    theta + alpha. Inverting it on the generalized forces gives eq. (41).
    """
    p = _p(params)
    return np.array([[p.servo_inertia + p.link_inertia, p.link_inertia], [p.link_inertia, p.link_inertia]], dtype=float)


def theta_alpha_model(params: RigParameters | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Return (A, B) of eq. (41) with state ``[theta, alpha, theta', alpha']`` and input V.

    theta'' = (K_stiff/J_eq) alpha - F1 theta' + F2 V;
    alpha'' = -K_stiff (J_eq + J_arm)/(J_eq J_arm) alpha + F1 theta' - F2 V
    (with F2 from paper-errata item 2). Built as ``M^-1`` times the generalized forces
    [motor torque - (B_eq + back-EMF damping) theta', -K_stiff alpha - B_arm alpha'],
    so a non-zero ``link_damping`` (0 in both sets) is included consistently.
    """
    p = _p(params)
    Minv = np.linalg.inv(mass_matrix(p))
    stiffness = np.array([[0.0, 0.0], [0.0, p.spring_stiffness]])
    damping = np.array([[p.back_emf_damping + p.viscous_damping, 0.0], [0.0, p.link_damping]])
    A = np.zeros((4, 4))
    A[0:2, 2:4] = np.eye(2)
    A[2:4, 0:2] = -Minv @ stiffness
    A[2:4, 2:4] = -Minv @ damping
    B = np.zeros((4, 1))
    B[2:4, 0] = Minv @ np.array([p.motor_torque_per_volt, 0.0])
    return A, B


def paper_coordinates_model(params: RigParameters | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Return (A, B) of eq. (44)-(45), state ``[y, y', theta, theta']``.

    Row 2 is y'' = (K_stiff/J_eq) F3 (y - theta) with F3 = -J_eq/J_arm
    (paper-errata item 4), row 4 is theta'' = (K_stiff/J_eq)(y - theta) - F1 theta' + F2 V
    from eq. (44); eq. (45) prints row 4 with an extra F3, which contradicts
    eq. (44) (paper-errata item 3). Requires ``link_damping == 0`` (the paper's model).
    """
    p = _p(params)
    k_eq = p.spring_stiffness / p.servo_inertia
    F3 = 1.0 - (p.servo_inertia + p.link_inertia) / p.link_inertia
    A = np.array(
        [[0.0, 1.0, 0.0, 0.0], [k_eq * F3, 0.0, -k_eq * F3, 0.0], [0.0, 0.0, 0.0, 1.0], [k_eq, 0.0, -k_eq, -p.F1]]
    )
    B = np.array([[0.0], [0.0], [0.0], [p.F2]])
    return A, B


def phase_variable_transform(params: RigParameters | None = None) -> np.ndarray:
    """Return T with ``z = T x``, z = [y, y', y'', y'''], x = [theta, alpha, theta', alpha'].

    T is the observability matrix of (A, C) with C = [1, 1, 0, 0]: rows
    C, CA, CA^2, CA^3. With B_arm = 0 it is, since J_arm y'' = -K_stiff alpha
    (eq. 42 with paper-errata item 4)::

        [[1, 1, 0, 0],
         [0, 0, 1, 1],
         [0, -K/J_arm, 0, 0],
         [0, 0, 0, -K/J_arm]]
    """
    A, _ = theta_alpha_model(params)
    C = np.array([[1.0, 1.0, 0.0, 0.0]])
    return np.vstack([C @ np.linalg.matrix_power(A, k) for k in range(4)])


def phase_variable_model(
    params: RigParameters | None = None, variant: str = "physical"
) -> tuple[np.ndarray, np.ndarray]:
    """Return (A_z, B_z) of eq. (46)-(47), state ``z = [y, y', y'', y''']``.

    Parameters
    ----------
    params : RigParameters, optional
        Paper set by default.
    variant : {"physical", "printed"}
        ``"physical"`` (default): ``T A T^-1`` and ``T B`` from the parameters;
        the last row is [0, -K_stiff F1/J_arm, -K_stiff (J_eq+J_arm)/(J_eq J_arm), -F1]
        = [0, -10011, -838.3, -28.24] and the input gain K_stiff F2/J_arm = 17622.
        ``"printed"``: eq. (47) exactly as printed, last row [0, -10007, -837, -28]
        and B = [0, 0, 0, 10007]. The printed gain is a misprint: 10007 is the
        neighbouring entry K_stiff F1/J_arm, and F2 as printed uses K_m where
        units need K_g (paper-errata item 2). For comparison only; never for simulation.
    """
    variant = choice("variant", variant, ("physical", "printed"))
    if variant == "printed":
        A = np.zeros((4, 4))
        A[0:3, 1:4] = np.eye(3)
        A[3] = PRINTED_PHASE_VARIABLE_A_ROW
        B = np.array([[0.0], [0.0], [0.0], [PRINTED_PHASE_VARIABLE_GAIN]])
        return A, B
    A, B = theta_alpha_model(params)
    T = phase_variable_transform(params)
    Az = T @ A @ np.linalg.inv(T)
    Bz = T @ B
    # Companion form holds by construction; clean the round-off in the structural zeros.
    Az[0:3] = np.hstack([np.zeros((3, 1)), np.eye(3)])
    Bz[0:3] = 0.0
    return Az, Bz


@dataclass(frozen=True)
class TransferFunction:
    """Transfer function V -> y = theta + alpha: ``num(s)/den(s)``, coefficients highest power first."""

    num: np.ndarray
    den: np.ndarray
    poles: np.ndarray

    def __call__(self, s):
        """Evaluate at complex frequency ``s`` (rad/s)."""
        return np.polyval(self.num, s) / np.polyval(self.den, s)


def voltage_to_link_angle(params: RigParameters | None = None) -> TransferFunction:
    """Return V -> y: K_stiff F2/J_arm / (s (s^3 + F1 s^2 + K(J_eq+J_arm)/(J_eq J_arm) s + K F1/J_arm)).

    Paper set: 17622 / (s (s^3 + 28.24 s^2 + 838.3 s + 10011)); poles 0, -15.61,
    -6.31 +- 24.52j (``docs/rig-parameters.md``).
    """
    A, B = theta_alpha_model(params)
    C = np.array([[1.0, 1.0, 0.0, 0.0]])
    num, den = signal.ss2tf(A, B, C, np.zeros((1, 1)))
    num = np.trim_zeros(np.where(np.abs(num[0]) < 1e-9 * np.abs(num).max(), 0.0, num[0]), "f")
    poles = np.linalg.eigvals(A)
    return TransferFunction(num=num, den=den, poles=poles[np.argsort(poles.real)[::-1]])


def state_space(params: RigParameters | None = None, coordinates: str = "theta_alpha"):
    """Return the linear rig model as a ``control.StateSpace`` (python-control) with named signals.

    Parameters
    ----------
    params : RigParameters, optional
        Paper set by default.
    coordinates : {"theta_alpha", "phase"}
        ``"theta_alpha"``: eq. (41) (:func:`theta_alpha_model`), states ``STATE``,
        outputs the four states and ``y`` = theta + alpha. ``"phase"``: eq. (46)
        (:func:`phase_variable_model`, physical gain), states and outputs
        ``PHASE_STATE``. Both have the one input ``V`` (motor voltage, V), so
        ``sys["y", "V"]`` is the transfer V -> y of :func:`voltage_to_link_angle`
        in either coordinates.

    Returns
    -------
    control.StateSpace
        Named ``"rig"``; its poles are those of :func:`voltage_to_link_angle`
        (paper set: 0, -15.61, -6.31 +- 24.52j).

    Raises
    ------
    ModuleNotFoundError
        When python-control is not installed (``pip install 'udesmc[control]'``).
    """
    choice("coordinates", coordinates, COORDINATES)
    try:
        import control
    except ImportError:
        raise ModuleNotFoundError(
            "udesmc.rig.analytic.state_space needs python-control; install it with: pip install 'udesmc[control]'",
            name="control",
        ) from None
    outputs: tuple[str, ...]
    if coordinates == "phase":
        A, B = phase_variable_model(params)
        states = outputs = PHASE_STATE
        C = np.eye(4)
    else:
        A, B = theta_alpha_model(params)
        states, outputs = STATE, STATE + ("y",)
        C = np.vstack([np.eye(4), [1.0, 1.0, 0.0, 0.0]])
    return control.ss(
        A, B, C, np.zeros((C.shape[0], 1)), inputs=["V"], outputs=list(outputs), states=list(states), name="rig"
    )
