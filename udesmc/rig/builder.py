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

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from udesmc.errors import ConfigError, choice, finite, positive
from udesmc.rig.parameters import RigParameters

SPRINGS = ("linear", "springs")
FRICTIONS = (None, "coulomb", "lugre")
INTEGRATORS = {
    "RK4": mujoco.mjtIntegrator.mjINT_RK4,
    "Euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}
ACTUATORS = ("auto", "general", "dcmotor")

SENSORS = {
    "theta": "joint position theta, rad",
    "alpha": "joint position alpha, rad",
    "theta_dot": "joint velocity theta', rad/s",
    "alpha_dot": "joint velocity alpha', rad/s",
    "motor_torque": "actuator force of `motor` at the motor shaft times eta_m eta_g (N m); times K_g is the load torque",
    "load_torque": "actuator torque on joint theta (load shaft), N m",
}

# Visual geometry (plausible dimensions; explicit inertials make them massless).
_BASE_SIZE = (0.07, 0.06, 0.05)  # half-sizes of the SRV02 body, m
_HUB_HEIGHT = 0.11  # height of the load gear / chassis, m
_LINK_HEIGHT = 0.02  # height of the arm above the chassis frame, m
_CHASSIS_MASS = 0.3  # kg, visual only: the chassis inertia about z is J_eq exactly


@dataclass(frozen=True)
class ModelOptions:
    """Switches of the rig model. The defaults are exactly the paper's linear model.

    Attributes
    ----------
    spring : {"linear", "springs"}
        ``"linear"``: joint stiffness K_stiff on ``alpha`` (the paper's model).
        ``"springs"``: two tendon springs with Quanser's anchor geometry, free
        length and initial tension (``RigParameters.spring_*``, anchors d, R, r);
        their rate and tension are scaled by K_stiff / Ks(closed form) so the
        stiffness at alpha = 0 equals ``spring_stiffness`` (factor 0.9996 with
        the paper set) unless ``springs_match_stiffness`` is False.
    springs_match_stiffness : bool
        See ``spring``. False keeps Quanser's rate and tension as given.
    inductance : bool
        Add the armature inductance L_m as a current state (``dcmotor``).
    friction : {None, "coulomb", "lugre"}
        ``"coulomb"``: ``frictionloss`` on theta of ``coulomb_friction``.
        ``"lugre"``: dcmotor LuGre friction at the motor shaft (``lugre``).
    coulomb_friction : float
        N m at the load shaft. Assumed (not identified): 0.01.
    lugre : tuple of 5 floats
        (sigma0 N m/rad, sigma1 N m s/rad, Coulomb N m, stiction N m, Stribeck
        velocity rad/s), all at the load shaft; mapped to the motor shaft by
        K_g. Assumed defaults: bristles with a 100 Hz stick resonance on J_eq,
        critically damped, Coulomb 0.01, stiction 0.012, Stribeck 0.1 rad/s.
    cogging : tuple of 3 floats or None
        (amplitude N m at the motor shaft, periods per motor revolution,
        phase rad) of the dcmotor cogging torque; None (default) for none.
    current_limit : float or None
        A, armature-current saturation (None = none; the VoltPAQ amplifier
        gives 4.2 A). Native ``forcerange`` of ``motor`` = +-eta_m eta_g K_t
        current_limit at the motor shaft, which clamps the current in the
        quasi-static model (and the torque, with inductance).
    actuator_delay : float
        s, MuJoCo's native actuator delay on ``motor`` (0 = none; ``nsample`` is
        sized to delay/timestep + 2). Measured: with Euler/implicitfast a delay
        of n timesteps shifts the response by exactly n steps; with RK4 the
        delayed control is sampled at the stage times, so the last stage of step
        n-1 already sees the new value (an O(timestep) leak).
    voltage_limit : float or None
        V, ctrlrange +-voltage_limit (amplifier/DAC limit, default 10 V).
        None removes the limit.
    timestep : float
        s, physics timestep (default 0.0005 s = 2 kHz, a divisor of the usual
        control periods 1 ms and 2 ms).
    integrator : {"RK4", "Euler", "implicit", "implicitfast"}
        Default RK4: 4th order, so the discrete model matches the continuous one
        to ~1e-9 at 0.5 ms and mjd_transitionFD converts back exactly via logm.
    actuator : {"auto", "general", "dcmotor"}
        ``"auto"`` uses a ``general`` actuator (exact paper torque) unless a
        dcmotor-only extra (inductance, LuGre, cogging) is on.
    """

    spring: str = "linear"
    springs_match_stiffness: bool = True
    inductance: bool = False
    friction: str | None = None
    coulomb_friction: float = 0.01
    lugre: tuple = (1018.0, 3.24, 0.01, 0.012, 0.1)
    cogging: tuple | None = None
    current_limit: float | None = None
    actuator_delay: float = 0.0
    voltage_limit: float | None = 10.0
    timestep: float = 0.0005
    integrator: str = "RK4"
    actuator: str = "auto"

    def __post_init__(self):
        choice("spring", self.spring, SPRINGS)
        if self.friction not in FRICTIONS:
            choice("friction", str(self.friction), [str(f) for f in FRICTIONS])
        choice("integrator", self.integrator, list(INTEGRATORS))
        choice("actuator", self.actuator, ACTUATORS)
        positive("coulomb_friction", self.coulomb_friction, allow_zero=True)
        if np.ndim(self.lugre) != 1 or len(self.lugre) != 5:
            raise ConfigError(f"lugre = {self.lugre!r} is not allowed; allowed: 5 numbers (sigma0, sigma1, Fc, Fs, vs)")
        positive("lugre", self.lugre)
        if self.cogging is not None:
            if np.ndim(self.cogging) != 1 or len(self.cogging) != 3:
                raise ConfigError(
                    f"cogging = {self.cogging!r} is not allowed; allowed: None or (amplitude, periods, phase)"
                )
            finite("cogging", self.cogging)
        positive("actuator_delay", self.actuator_delay, allow_zero=True)
        if self.current_limit is not None:
            positive("current_limit", self.current_limit)
        if self.voltage_limit is not None:
            positive("voltage_limit", self.voltage_limit)
        positive("timestep", self.timestep)
        if self.actuator == "general" and self.needs_dcmotor:
            raise ConfigError(
                "actuator = 'general' is not allowed with inductance/LuGre/cogging; allowed: 'dcmotor' or 'auto'"
            )

    @property
    def needs_dcmotor(self) -> bool:
        """True if a switched-on extra exists only in MuJoCo's ``dcmotor``."""
        return self.inductance or self.friction == "lugre" or self.cogging is not None

    @property
    def uses_dcmotor(self) -> bool:
        """True if the actuator is a ``dcmotor`` (see :func:`dcmotor_constants`)."""
        return self.actuator == "dcmotor" or (self.actuator == "auto" and self.needs_dcmotor)


def _options(options: ModelOptions | None, overrides: dict) -> ModelOptions:
    options = options or ModelOptions()
    names = [f.name for f in dataclasses.fields(ModelOptions)]
    for name in overrides:
        choice("option", name, names)
    return dataclasses.replace(options, **overrides)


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
    _check_stiff_states(p, o)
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
    if o.friction == "coulomb":
        theta.frictionloss = o.coulomb_friction
    _visual(chassis, "cylinder", size=[0.03, 0.01], rgba=[0.7, 0.7, 0.72, 1])
    _visual(chassis, "box", size=[0.02, 0.045, 0.004], pos=[0.015, 0, 0.012], rgba=[0.2, 0.3, 0.6, 1])

    # Link arm: hinge alpha about the same axis, J_arm about the pivot.
    link = chassis.add_body(name="link", pos=[0, 0, _LINK_HEIGHT])
    link_com = p.link_length / 2
    izz = p.link_inertia - p.link_mass * link_com**2
    link.explicitinertial = True
    link.mass = p.link_mass
    link.ipos = [link_com, 0, 0]
    link.inertia = [izz * 1e-3, izz, izz]
    alpha = link.add_joint(name="alpha", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1])
    alpha.damping = [p.link_damping, 0.0, 0.0]
    if o.spring == "linear":
        alpha.stiffness = [p.spring_stiffness, 0.0, 0.0]
    _visual(link, "box", size=[p.link_length / 2, 0.0095, 0.0016], pos=[link_com, 0, 0], rgba=[0.85, 0.55, 0.1, 1])
    link.add_site(name="link_tip", pos=[p.link_length, 0, 0], size=[0.004, 0, 0])

    if o.spring == "springs":
        g = spring_geometry(p, o.springs_match_stiffness)
        arm = link.add_site(
            name="spring_arm_anchor", pos=[g["arm_anchor"][0], g["arm_anchor"][1], 0], size=[0.003, 0, 0]
        )
        for side, (x, y) in zip(("left", "right"), g["hub_anchors"]):
            chassis.add_site(name=f"spring_hub_{side}", pos=[x, y, _LINK_HEIGHT], size=[0.003, 0, 0])
            tendon = spec.add_tendon(name=f"spring_{side}")
            tendon.stiffness = [g["rate"], 0.0, 0.0]
            tendon.springlength = [0.0, g["springlength"]]
            tendon.width = 0.002
            tendon.rgba = [0.6, 0.6, 0.6, 1]
            tendon.wrap_site(f"spring_hub_{side}")
            tendon.wrap_site(arm.name)

    _add_motor(spec, p, o)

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


LUGRE_RK4_MAX_TIMESTEP = 1e-4
"""s: largest RK4 timestep measured stable with the default LuGre bristles (0.5 ms diverges)."""


def _check_stiff_states(p: RigParameters, o: ModelOptions) -> None:
    """RK4 is explicit: the current (L_m/R_m = 69 us) and the LuGre bristle state need small steps.

    MuJoCo's Euler and implicitfast integrate these actuator states stably at 0.5 ms (measured).
    """
    if o.integrator != "RK4":
        return
    checks = []
    if o.inductance:
        checks.append(("inductance=True", 2.0 * p.armature_inductance / p.armature_resistance, "2 L_m/R_m"))
    if o.friction == "lugre":
        checks.append(("friction='lugre'", LUGRE_RK4_MAX_TIMESTEP, "measured"))
    for what, limit, why in checks:
        if o.timestep > limit:
            raise ConfigError(
                f"timestep = {o.timestep!r} is not allowed with {what} and integrator='RK4'; allowed: "
                f"<= {limit:.3g} s ({why}), or integrator='Euler'/'implicitfast' (measured stable at 0.5 ms)"
            )


def _visual(body, kind: str, **kwargs):
    geom_type = {"box": mujoco.mjtGeom.mjGEOM_BOX, "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER}[kind]
    return body.add_geom(type=geom_type, contype=0, conaffinity=0, group=2, mass=0, **kwargs)


def _add_motor(spec: mujoco.MjSpec, p: RigParameters, o: ModelOptions) -> None:
    motor = spec.add_actuator(name="motor", target="theta", trntype=mujoco.mjtTrn.mjTRN_JOINT)
    if o.uses_dcmotor and p.input_gain != 1.0:
        raise ConfigError(
            f"input_gain = {p.input_gain!r} is not allowed with the dcmotor actuator (inductance, LuGre friction "
            "or cogging): its one motor constant sets torque and back-EMF together; allowed: input_gain = 1, or "
            "the general actuator"
        )
    if o.uses_dcmotor:
        c = dcmotor_constants(p)
        kwargs = {"motorconst": list(c["motorconst"]), "resistance": c["resistance"]}
        if o.inductance:
            kwargs["inductance"] = [c["inductance"], 0.0]
        if o.cogging is not None:
            kwargs["cogging"] = list(o.cogging)
        if o.friction == "lugre":
            s0, s1, fc, fs, vs = o.lugre
            g = p.gear_ratio
            # load-shaft values -> motor shaft: torques / K_g, stiffness & damping / K_g^2, speed * K_g
            kwargs["lugre"] = [s0 / g**2, s1 / g**2, fc / g, fs / g, vs * g]
        motor.set_to_dcmotor(**kwargs)
        motor.gear = [c["gear"], 0, 0, 0, 0, 0]
    else:
        # Paper's torque (Sec. 6): at the motor shaft force = eta K_t/R_m (V - K_m omega_motor),
        # omega_motor = K_g theta' (actuator velocity with gear K_g); times K_g at the load shaft.
        # The input gain g (amplifier) scales the voltage only: gain g eta K_t/R_m, bias -eta K_t K_m/R_m.
        eta = p.motor_efficiency * p.gearbox_efficiency
        motor.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        motor.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        gain = eta * p.torque_constant / p.armature_resistance
        motor.gainprm = [p.input_gain * gain] + [0.0] * 9
        motor.biasprm = [0.0, 0.0, -gain * p.back_emf_constant] + [0.0] * 7
        motor.dyntype = mujoco.mjtDyn.mjDYN_NONE
        motor.gear = [p.gear_ratio, 0, 0, 0, 0, 0]
    if o.voltage_limit is not None:
        motor.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        motor.ctrlrange = [-o.voltage_limit, o.voltage_limit]
    else:
        motor.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
    if o.current_limit is not None:
        limit = p.motor_efficiency * p.gearbox_efficiency * p.torque_constant * o.current_limit
        motor.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        motor.forcerange = [-limit, limit]
    if o.actuator_delay > 0:
        motor.delay = o.actuator_delay
        motor.nsample = int(math.ceil(o.actuator_delay / o.timestep)) + 2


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

    Quasi-static models: (g V - K_g K_m theta')/R_m with V the (clamped) control and g ``input_gain``.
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
    speed = float(data.joint("theta").qvel[0])
    return (p.input_gain * v - p.gear_ratio * p.back_emf_constant * speed) / p.armature_resistance
