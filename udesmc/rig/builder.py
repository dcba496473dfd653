"""Build the MuJoCo model of the rig with :class:`mujoco.MjSpec` (the source of truth).

``models/rotflex/rotflex.xml`` is the same model written out by hand for
readers and viewers; ``tests/model`` compiles it and checks it against
:func:`build_model` with the default options.

Names are an interface: joints ``theta`` (servo load shaft + flexible-joint
chassis, about the vertical z axis) and ``alpha`` (link deflection relative to
the chassis, same axis), actuator ``motor`` (control = motor voltage in V),
sensors listed in :data:`SENSORS`.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from udesmc.rig import effects
from udesmc.rig.builtin_effects import FRICTIONS, LUGRE_RK4_MAX_TIMESTEP, SPRINGS
from udesmc.rig.options import ACTUATORS, INTEGRATOR_NAMES, ModelOptions
from udesmc.rig.parameters import RigParameters

__all__ = [
    "ACTUATORS",
    "FRICTIONS",
    "INTEGRATORS",
    "LUGRE_RK4_MAX_TIMESTEP",
    "SENSORS",
    "SPRINGS",
    "ModelOptions",
    "build_model",
    "build_scene_spec",
    "build_spec",
    "dcmotor_constants",
    "model_directory",
    "motor_current",
    "quiet_mujoco_log",
    "scene_path",
    "spring_geometry",
]

#: MuJoCo's integrators by name (the names: udesmc.rig.options.INTEGRATOR_NAMES)
INTEGRATORS = {name: getattr(mujoco.mjtIntegrator, f"mjINT_{name.upper()}") for name in INTEGRATOR_NAMES}

SENSORS = {
    "theta": "joint position theta, rad",
    "alpha": "joint position alpha, rad",
    "theta_dot": "joint velocity theta', rad/s",
    "alpha_dot": "joint velocity alpha', rad/s",
    "motor_torque": "actuator force of `motor` at the motor shaft times eta_m eta_g (N m); "
    "times K_g is the load torque",
    "load_torque": "actuator torque on joint theta (load shaft), N m",
}

# Visual geometry (plausible dimensions; explicit inertials make them massless).
_BASE_SIZE = (0.07, 0.06, 0.05)  # half-sizes of the SRV02 body, m
_HUB_HEIGHT = 0.11  # height of the load gear / chassis, m
_LINK_HEIGHT = 0.02  # height of the arm above the chassis frame, m
_CHASSIS_MASS = 0.3  # kg, visual only: the chassis inertia about z is J_eq exactly


def _options(options: ModelOptions | None, overrides: dict) -> ModelOptions:
    return (options or ModelOptions()).replace(**overrides)


def model_directory() -> Path:
    """Return the folder holding ``rotflex.xml`` and ``scene.xml`` (repository or installed package)."""
    here = Path(__file__).resolve().parent
    for candidate in (here / "models" / "rotflex", here.parents[1] / "models" / "rotflex"):
        if (candidate / "scene.xml").is_file():
            return candidate
    raise FileNotFoundError("models/rotflex/scene.xml not found next to the package or in the repository")


def scene_path() -> Path:
    """Return the path of ``scene.xml``."""
    return model_directory() / "scene.xml"


def dcmotor_constants(params: RigParameters) -> dict:
    """Return the ``dcmotor`` constants that reproduce the paper's torque exactly.

    MuJoCo 4.0.1's ``dcmotor`` uses one constant K = sqrt(Kt Ke) for torque and
    back-EMF; with ``gear`` G its load torque is G K/R (V - G K omega). The
    paper's load torque is eta_m eta_g K_g K_t/R_m (V - K_g K_m omega). Choosing
    K = K_m, G = K_g and R' = R_m K_m/(eta_m eta_g K_t) makes both coefficients
    equal; the efficiencies are folded into the resistance. Consequences: the
    model's current state is eta_m eta_g K_t/K_m times the physical current (the
    builder's L' = L_m R'/R_m keeps the electrical time constant L_m/R_m), and
    the resistive heating (``thermal``) would be wrong by the same factor.
    """
    eta = params.motor_efficiency * params.gearbox_efficiency
    resistance = params.armature_resistance * params.back_emf_constant / (eta * params.torque_constant)
    return {
        "motorconst": (params.back_emf_constant, params.back_emf_constant),
        "resistance": resistance,
        "gear": params.gear_ratio,
        "inductance": params.armature_inductance * resistance / params.armature_resistance,
        "current_scale": eta * params.torque_constant / params.back_emf_constant,
    }


def spring_geometry(params: RigParameters, match_stiffness: bool = True) -> dict:
    """Return the tendon-spring geometry and constants of the ``springs`` variant.

    Pivot at the origin, arm along +x: the two chassis anchors at (d, +-r),
    the arm anchor at (R, 0). Each spring has force F_r + K (l - L) for l > L
    (extension spring with initial tension), i.e. a MuJoCo tendon with
    ``stiffness`` K and ``springlength`` = [0, L - F_r/K] (no force below
    L - F_r/K: a spring cannot push). With ``match_stiffness`` K and F_r are
    scaled by K_stiff / Ks, Ks being Quanser's closed form (linear in both).
    """
    ks = params.closed_form_spring_stiffness
    scale = params.spring_stiffness / ks if match_stiffness else 1.0
    rate = params.spring_rate * scale
    tension = params.spring_initial_tension * scale
    return {
        "hub_anchors": (
            (params.hub_anchor_distance, params.anchor_offset),
            (params.hub_anchor_distance, -params.anchor_offset),
        ),
        "arm_anchor": (params.arm_anchor_distance, 0.0),
        "rate": rate,
        "initial_tension": tension,
        "free_length": params.spring_free_length,
        "springlength": params.spring_free_length - tension / rate,
        "scale": scale,
        "closed_form_stiffness": ks * scale,
    }


def build_spec(params: RigParameters | None = None, options: ModelOptions | None = None, **overrides) -> mujoco.MjSpec:
    """Return the rig (no floor/light: see :func:`build_scene_spec`) as an :class:`mujoco.MjSpec`.

    Parameters
    ----------
    params : RigParameters, optional
        Paper set by default.
    options : ModelOptions, optional
        Defaults: the paper's linear model.
    **overrides
        Any :class:`ModelOptions` field, e.g. ``spring="springs"``; an unknown
        name raises ConfigError with the closest valid one.
    """
    p = params if params is not None else RigParameters.paper()
    o = _options(options, overrides)
    for effect in effects.effects():  # limits that span settings (RK4 and the fast actuator states)
        if effect.check is not None:
            effect.check(o.effects, o.timestep, o.integrator, p)
    spec = mujoco.MjSpec()
    spec.modelname = "rotflex"
    spec.compiler.degree = False
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    spec.option.timestep = o.timestep
    spec.option.integrator = INTEGRATORS[o.integrator]

    # Fixed base: the SRV02 body (visual only).
    base = spec.worldbody.add_body(name="base", pos=[0, 0, _BASE_SIZE[2]])
    _visual(base, "box", size=list(_BASE_SIZE), rgba=[0.15, 0.15, 0.18, 1])

    # Load gear + flexible-joint chassis: hinge theta about z, inertia J_eq about z.
    chassis = base.add_body(name="chassis", pos=[0, 0, _BASE_SIZE[2] + 0.01])
    chassis.explicitinertial = True
    chassis.mass = _CHASSIS_MASS
    chassis.ipos = [0, 0, 0]
    chassis.inertia = [p.servo_inertia / 2, p.servo_inertia / 2, p.servo_inertia]
    theta = chassis.add_joint(name="theta", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1])
    theta.damping = [p.viscous_damping, 0.0, 0.0]
    _visual(chassis, "cylinder", size=[0.03, 0.01], rgba=[0.7, 0.7, 0.72, 1])
    _visual(chassis, "box", size=[0.02, 0.045, 0.004], pos=[0.015, 0, 0.012], rgba=[0.2, 0.3, 0.6, 1])

    # Link arm: hinge alpha about the same axis, J_arm about the pivot (its stiffness: the spring effect).
    link = chassis.add_body(name="link", pos=[0, 0, _LINK_HEIGHT])
    link_com = p.link_length / 2
    izz = p.link_inertia - p.link_mass * link_com**2
    link.explicitinertial = True
    link.mass = p.link_mass
    link.ipos = [link_com, 0, 0]
    link.inertia = [izz * 1e-3, izz, izz]
    alpha = link.add_joint(name="alpha", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1])
    alpha.damping = [p.link_damping, 0.0, 0.0]
    _visual(link, "box", size=[p.link_length / 2, 0.0095, 0.0016], pos=[link_com, 0, 0], rgba=[0.85, 0.55, 0.1, 1])
    link.add_site(name="link_tip", pos=[p.link_length, 0, 0], size=[0.004, 0, 0])

    # The effects (udesmc.rig.effects): first on the joints, then the motor and on it.
    parts = effects.ModelParts(mujoco, spec, p, o.timestep, o.integrator, o.effects, chassis, link, theta, alpha)
    for effect in effects.effects():
        if effect.on_joints is not None:
            effect.on_joints(parts)
    parts.motor = _add_motor(spec, p, o)
    for effect in effects.effects():
        if effect.on_motor is not None:
            effect.on_motor(parts)

    sensors = [
        ("theta", mujoco.mjtSensor.mjSENS_JOINTPOS, mujoco.mjtObj.mjOBJ_JOINT, "theta"),
        ("alpha", mujoco.mjtSensor.mjSENS_JOINTPOS, mujoco.mjtObj.mjOBJ_JOINT, "alpha"),
        ("theta_dot", mujoco.mjtSensor.mjSENS_JOINTVEL, mujoco.mjtObj.mjOBJ_JOINT, "theta"),
        ("alpha_dot", mujoco.mjtSensor.mjSENS_JOINTVEL, mujoco.mjtObj.mjOBJ_JOINT, "alpha"),
        ("motor_torque", mujoco.mjtSensor.mjSENS_ACTUATORFRC, mujoco.mjtObj.mjOBJ_ACTUATOR, "motor"),
        ("load_torque", mujoco.mjtSensor.mjSENS_JOINTACTFRC, mujoco.mjtObj.mjOBJ_JOINT, "theta"),
    ]
    for name, kind, objtype, objname in sensors:
        spec.add_sensor(name=name, type=kind, objtype=objtype, objname=objname)

    spec.add_key(name="rest", qpos=[0.0, 0.0], qvel=[0.0, 0.0])
    return spec


def _visual(body, kind: str, **kwargs):
    geom_type = {"box": mujoco.mjtGeom.mjGEOM_BOX, "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER}[kind]
    return body.add_geom(type=geom_type, contype=0, conaffinity=0, group=2, mass=0, **kwargs)


def _add_motor(spec: mujoco.MjSpec, p: RigParameters, o: ModelOptions):
    """Add the actuator ``motor`` on theta and return it.

    MuJoCo's ``dcmotor`` when an effect needs it (with the effects' dcmotor settings), else a
    ``general`` actuator with the paper's torque; its limits and delay are the effects'
    ``on_motor`` hooks.
    """
    motor = spec.add_actuator(name="motor", target="theta", trntype=mujoco.mjtTrn.mjTRN_JOINT)
    if o.uses_dcmotor:
        c = dcmotor_constants(p)
        kwargs = {"motorconst": list(c["motorconst"]), "resistance": c["resistance"]}
        for effect in effects.effects():
            if effect.dcmotor is not None:
                kwargs.update(effect.dcmotor(o.effects, p, c))
        motor.set_to_dcmotor(**kwargs)
        motor.gear = [c["gear"], 0, 0, 0, 0, 0]
    else:
        # Paper's torque (Sec. 6): at the motor shaft force = eta K_t/R_m (V - K_m omega_motor),
        # omega_motor = K_g theta' (actuator velocity with gear K_g); times K_g at the load shaft.
        eta = p.motor_efficiency * p.gearbox_efficiency
        motor.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        motor.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        gain = eta * p.torque_constant / p.armature_resistance
        motor.gainprm = [gain] + [0.0] * 9
        motor.biasprm = [0.0, 0.0, -gain * p.back_emf_constant] + [0.0] * 7
        motor.dyntype = mujoco.mjtDyn.mjDYN_NONE
        motor.gear = [p.gear_ratio, 0, 0, 0, 0, 0]
    return motor


def build_scene_spec(
    params: RigParameters | None = None, options: ModelOptions | None = None, **overrides
) -> mujoco.MjSpec:
    """Return :func:`build_spec` plus floor, light and camera (as ``scene.xml``)."""
    spec = build_spec(params, options, **overrides)
    spec.worldbody.add_geom(
        name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0.5, 0.5, 0.05], rgba=[0.35, 0.38, 0.4, 1]
    )
    spec.worldbody.add_light(name="top", pos=[0, 0, 1.5], dir=[0, 0, -1])
    spec.worldbody.add_camera(name="overview", pos=[0.55, -0.55, 0.55], xyaxes=[0.707, 0.707, 0, -0.4, 0.4, 0.82])
    return spec


def quiet_mujoco_log() -> None:
    """Switch off MuJoCo's own message output, process-wide: its console lines and ``MUJOCO_LOG.TXT``.

    MuJoCo's default handler prints every warning (a bad control, an unstable step) to
    stdout and appends it to ``MUJOCO_LOG.TXT`` in the working directory. The commands
    call this: the closed loop counts the warnings of every MjData (``MjData.warning``)
    and names them in its one-line divergence message instead. Uses ``mujoco.MjLogConfig``
    (MuJoCo's logging settings: console and file output off).
    """
    config = mujoco.MjLogConfig.get()
    config.logto_console = False
    config.logto_file = False
    config.set()


def build_model(
    params: RigParameters | None = None, options: ModelOptions | None = None, **overrides
) -> mujoco.MjModel:
    """Compile and return the rig model; see :func:`build_spec` for the arguments."""
    return build_spec(params, options, **overrides).compile()


def motor_current(model: mujoco.MjModel, data: mujoco.MjData, params: RigParameters | None = None) -> float:
    """Return the physical armature current in A.

    Quasi-static models: (V - K_g K_m theta')/R_m with V the (clamped) control.
    With ``inductance`` the dcmotor current state divided by
    ``dcmotor_constants(p)["current_scale"]`` (see :func:`dcmotor_constants`).
    """
    p = params if params is not None else RigParameters.paper()
    act = model.actuator("motor")
    if act.actnum[0] > 0 and model.actuator_dyntype[act.id] == mujoco.mjtDyn.mjDYN_DCMOTOR and act.dynprm[0] > 0:
        return float(data.act[act.actadr[0]]) / dcmotor_constants(p)["current_scale"]
    v = float(data.actuator("motor").ctrl[0])
    if model.actuator_ctrllimited[act.id]:
        v = float(np.clip(v, *model.actuator_ctrlrange[act.id]))
    return (v - p.gear_ratio * p.back_emf_constant * float(data.joint("theta").qvel[0])) / p.armature_resistance
