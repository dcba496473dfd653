"""The built-in unmodelled effects of the rig, each one :class:`~udesmc.rig.effects.Effect` declaration.

Registered in this order (it is the order of the ``[plant]`` keys in a configuration's dump):
the spring, the amplifier's voltage limit, the armature inductance, friction, cogging, the
current limit and MuJoCo's actuator delay. The parameters, their sources and the reasons for
every assumed value: ``docs/rig-parameters.md`` and ``docs/assumptions.md``; the MuJoCo
features each hook uses: the docstrings of :mod:`udesmc.rig.builder`.
"""

from __future__ import annotations

import math

from udesmc import errors
from udesmc.rig.effects import CatalogueEntry, Effect, ModelParts, Setting, at_least_zero, flag, numbers, one_of

__all__ = ["LUGRE_RK4_MAX_TIMESTEP", "SPRINGS", "FRICTIONS"]

SPRINGS = ("linear", "springs")
FRICTIONS = ("none", "coulomb", "lugre")
#: s: largest RK4 timestep measured stable with the default LuGre bristles (0.5 ms diverges)
LUGRE_RK4_MAX_TIMESTEP = 1e-4


def _rk4_limit(what: str, timestep: float, integrator: str, limit: float, why: str) -> None:
    """RK4 is explicit: a fast actuator state (the current, the LuGre bristles) needs a small step."""
    if integrator == "RK4" and timestep > limit:
        raise errors.ConfigError(
            f"timestep = {timestep!r} is not allowed with {what} and integrator='RK4'; allowed: "
            f"<= {limit:.3g} s ({why}), or integrator='Euler'/'implicitfast' (measured stable at 0.5 ms)"
        )


# ------------------------------------------------------------------ spring
def _spring_on_joints(parts: ModelParts) -> None:
    from udesmc.rig.builder import spring_geometry

    p, v = parts.params, parts.values
    if v["spring"] == "linear":
        parts.alpha.stiffness = [p.spring_stiffness, 0.0, 0.0]
        return
    g = spring_geometry(p, v["springs_match_stiffness"])
    link_height = parts.link.pos[2]
    arm = parts.link.add_site(
        name="spring_arm_anchor", pos=[g["arm_anchor"][0], g["arm_anchor"][1], 0], size=[0.003, 0, 0]
    )
    for side, (x, y) in zip(("left", "right"), g["hub_anchors"], strict=True):
        parts.chassis.add_site(name=f"spring_hub_{side}", pos=[x, y, link_height], size=[0.003, 0, 0])
        tendon = parts.spec.add_tendon(name=f"spring_{side}")
        tendon.stiffness = [g["rate"], 0.0, 0.0]
        tendon.springlength = [0.0, g["springlength"]]
        tendon.width = 0.002
        tendon.rgba = [0.6, 0.6, 0.6, 1]
        tendon.wrap_site(f"spring_hub_{side}")
        tendon.wrap_site(arm.name)


SPRING = Effect(
    name="spring",
    settings=(
        Setting(
            "spring",
            "linear",
            '"linear" (the paper: joint stiffness K_stiff on alpha) or "springs" (two tendon springs with '
            "Quanser's anchor geometry, free length and initial tension; nonlinear)",
            one_of(*SPRINGS),
        ),
        Setting(
            "springs_match_stiffness",
            True,
            "scale the springs' rate and tension so that the stiffness at alpha = 0 equals spring_stiffness "
            "(factor 0.9996 with the paper set); false keeps Quanser's values",
            flag,
            exposed=False,
        ),
    ),
    doc="the link's springs: the paper's linear stiffness, or Quanser's two tendon springs",
    on_joints=_spring_on_joints,
    catalogue={
        "springs": CatalogueEntry(('plant.spring="springs"',), "Quanser's two tendon springs (spring 2, anchors B/2)")
    },
)


# ------------------------------------------------------------ voltage limit
def _voltage_on_motor(parts: ModelParts) -> None:
    limit, limited = parts.values["voltage_limit"], parts.mujoco.mjtLimited
    if limit > 0:
        parts.motor.ctrllimited = limited.mjLIMITED_TRUE
        parts.motor.ctrlrange = [-limit, limit]
    else:
        parts.motor.ctrllimited = limited.mjLIMITED_FALSE


VOLTAGE_LIMIT = Effect(
    name="voltage_limit",
    settings=(
        Setting(
            "voltage_limit",
            10.0,
            "V, the amplifier's limit: ctrlrange +-voltage_limit of the motor (default 10 V, Quanser's DAC); "
            "0 removes it",
            at_least_zero,
            off=0.0,
        ),
    ),
    doc="the amplifier's voltage limit (both engines clamp the command)",
    mujoco_only=False,
    on_motor=_voltage_on_motor,
    catalogue={"voltage_limit": CatalogueEntry(("plant.voltage_limit=10.0",), "Quanser DAC +-10 V")},
)


# --------------------------------------------------------------- inductance
def _inductance_check(values, timestep: float, integrator: str, params) -> None:
    if values["inductance"]:
        limit = 2.0 * params.armature_inductance / params.armature_resistance
        _rk4_limit("inductance=True", timestep, integrator, limit, "2 L_m/R_m")


INDUCTANCE = Effect(
    name="inductance",
    settings=(
        Setting(
            "inductance", False, "the armature inductance L_m as a current state of MuJoCo's dcmotor (on/off)", flag
        ),
    ),
    doc="the motor's armature inductance (the current as a state, L_m/R_m = 69 us)",
    needs_dcmotor=lambda v: bool(v["inductance"]),
    dcmotor=lambda v, p, c: {"inductance": [c["inductance"], 0.0]} if v["inductance"] else {},
    check=_inductance_check,
    catalogue={
        "inductance": CatalogueEntry(
            ("plant.inductance=true", "plant.timestep=0.0001"),
            "L_m = 0.18 mH (SRV02 manual), L/R = 69 us; RK4 needs <= 0.138 ms",
            predict=True,
        )
    },
)


# ----------------------------------------------------------------- friction
def _friction_on_joints(parts: ModelParts) -> None:
    if parts.values["friction"] == "coulomb":
        parts.theta.frictionloss = parts.values["coulomb_friction"]


def _lugre_dcmotor(values, params, constants) -> dict:
    if values["friction"] != "lugre":
        return {}
    s0, s1, fc, fs, vs = values["lugre"]
    g = params.gear_ratio
    # load-shaft values -> motor shaft: torques / K_g, stiffness & damping / K_g^2, speed * K_g
    return {"lugre": [s0 / g**2, s1 / g**2, fc / g, fs / g, vs * g]}


def _friction_check(values, timestep: float, integrator: str, params) -> None:
    if values["friction"] == "lugre":
        _rk4_limit("friction='lugre'", timestep, integrator, LUGRE_RK4_MAX_TIMESTEP, "measured")


FRICTION = Effect(
    name="friction",
    settings=(
        Setting(
            "friction",
            "none",
            '"none", "coulomb" (frictionloss on theta of coulomb_friction) or "lugre" (dcmotor LuGre friction '
            "at the motor shaft, the parameters of lugre)",
            one_of(*FRICTIONS),
        ),
        Setting(
            "coulomb_friction",
            0.01,
            "N m at the load shaft for friction = coulomb (assumed 0.01, not identified)",
            at_least_zero,
        ),
        Setting(
            "lugre",
            (1018.0, 3.24, 0.01, 0.012, 0.1),
            "(sigma0 N m/rad, sigma1 N m s/rad, Coulomb N m, stiction N m, Stribeck velocity rad/s) at the "
            "load shaft, mapped to the motor shaft by K_g; assumed: bristles with a 100 Hz stick resonance on "
            "J_eq, critically damped, Coulomb 0.01, stiction 0.012, Stribeck 0.1 rad/s",
            numbers(5, empty=False, what="sigma0, sigma1, Fc, Fs, vs", positive=True),
            exposed=False,
        ),
    ),
    doc="friction of the load shaft: Coulomb (MuJoCo's frictionloss) or LuGre (dcmotor)",
    on_joints=_friction_on_joints,
    needs_dcmotor=lambda v: v["friction"] == "lugre",
    dcmotor=_lugre_dcmotor,
    check=_friction_check,
    catalogue={
        "coulomb": CatalogueEntry(
            ('plant.friction="coulomb"', "plant.coulomb_friction=0.01"), "assumed 0.01 N m at the load shaft"
        ),
        "lugre": CatalogueEntry(
            ('plant.friction="lugre"', "plant.timestep=0.0001"), "assumed LuGre (builder defaults); RK4 needs <= 0.1 ms"
        ),
    },
)


# ------------------------------------------------------------------ cogging
COGGING = Effect(
    name="cogging",
    settings=(
        Setting(
            "cogging",
            (),
            "(amplitude N m at the motor shaft, periods per motor revolution, phase rad) of the dcmotor cogging "
            "torque; [] (default) for none",
            numbers(3, empty=True, what="amplitude N m, periods per revolution, phase rad"),
        ),
    ),
    doc="the motor's cogging torque (dcmotor)",
    needs_dcmotor=lambda v: len(v["cogging"]) > 0,
    dcmotor=lambda v, p, c: {"cogging": list(v["cogging"])} if v["cogging"] else {},
    catalogue={
        "cogging": CatalogueEntry(
            ("plant.cogging=[0.0005, 12.0, 0.0]", "plant.timestep=0.0001"),
            "assumed: 0.5 mN m at the motor shaft (1.7 % of stall torque at 10 V), 12 periods/rev",
        )
    },
)


# ------------------------------------------------------------ current limit
def _current_on_motor(parts: ModelParts) -> None:
    amps = parts.values["current_limit"]
    if amps > 0:
        p = parts.params
        limit = p.motor_efficiency * p.gearbox_efficiency * p.torque_constant * amps
        parts.motor.forcelimited = parts.mujoco.mjtLimited.mjLIMITED_TRUE
        parts.motor.forcerange = [-limit, limit]


CURRENT_LIMIT = Effect(
    name="current_limit",
    settings=(
        Setting(
            "current_limit",
            0.0,
            "A, the armature-current limit (0 = none; the VoltPAQ amplifier gives 4.2 A): forcerange "
            "+-eta_m eta_g K_t current_limit of the motor, which clamps the current in the quasi-static model "
            "(and the torque, with inductance)",
            at_least_zero,
        ),
    ),
    doc="the amplifier's current limit",
    on_motor=_current_on_motor,
)


# ----------------------------------------------------------- actuator delay
def _delay_on_motor(parts: ModelParts) -> None:
    delay = parts.values["actuator_delay"]
    if delay > 0:
        parts.motor.delay = delay
        parts.motor.nsample = int(math.ceil(delay / parts.timestep)) + 2


ACTUATOR_DELAY = Effect(
    name="actuator_delay",
    settings=(
        Setting(
            "actuator_delay",
            0.0,
            "s, MuJoCo's native actuator delay on the motor (0 = none; nsample = delay/timestep + 2). With "
            "Euler/implicitfast a delay of n timesteps shifts the response by exactly n steps; with RK4 the "
            "delayed control is sampled at the stage times (an O(timestep) leak)",
            at_least_zero,
        ),
    ),
    doc="a transport delay of the motor's input (MuJoCo's actuator delay)",
    on_motor=_delay_on_motor,
    catalogue={
        "actuator_delay": CatalogueEntry(
            ("plant.actuator_delay=0.001", 'plant.integrator="implicitfast"'),
            "1 ms transport delay, MuJoCo native (exact with implicitfast)",
            predict=True,
        )
    },
)

BUILTIN_EFFECTS = (SPRING, VOLTAGE_LIMIT, INDUCTANCE, FRICTION, COGGING, CURRENT_LIMIT, ACTUATOR_DELAY)


def _register() -> None:
    from udesmc.rig.effects import register_effect

    for effect in BUILTIN_EFFECTS:
        register_effect(effect)


_register()
