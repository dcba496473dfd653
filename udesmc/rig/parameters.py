"""Physical parameters of the Quanser SRV02 + rotary flexible joint, in SI units.

Two named sets: :meth:`RigParameters.paper` (the default everywhere; Sec. 6 of the
paper, with the two unprinted values K_m and B_eq chosen so that F1 = 28.24) and
:meth:`RigParameters.quanser` (the vendor's SRV02 manual and ``config_rotflex.m``).
Variants come from :meth:`RigParameters.scaled` or :func:`dataclasses.replace`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from udesmc.errors import ConfigError, choice, positive

__all__ = ["INCH", "RigParameters", "disturbance_torque_per_volt"]

INCH = 0.0254
"""Metres per inch (Quanser's geometry is given in inches)."""

# Fields that may be zero (everything else must be > 0).
_MAY_BE_ZERO = frozenset({"link_damping"})
# Fields that are efficiencies, so must lie in (0, 1].
_EFFICIENCIES = frozenset({"motor_efficiency", "gearbox_efficiency"})


@dataclass(frozen=True)
class RigParameters:
    """Physical parameters of the rig (SI units).

    Attributes
    ----------
    spring_stiffness : float
        K_stiff, N m/rad: link spring stiffness at alpha = 0. Paper Sec. 6: 1.248.
    motor_efficiency : float
        eta_m, dimensionless in (0, 1]. Paper Sec. 6 / SRV02 manual: 0.69.
    gearbox_efficiency : float
        eta_g, dimensionless in (0, 1]. Paper Sec. 6 / SRV02 manual: 0.90.
    torque_constant : float
        K_t, N m/A. Paper Sec. 6: 0.00767 (SRV02 manual 7.68e-3).
    back_emf_constant : float
        K_m, V s/rad. Not printed in the paper; 0.00767 (Quanser config code)
        reproduces its F1 = 28 (computed 28.24). ``docs/paper-errata.md``, "Values
        the paper does not give"; sources in ``docs/rig-parameters.md``.
    gear_ratio : float
        K_g, dimensionless: high-gear ratio 70 (paper Sec. 6, SRV02 manual).
    servo_inertia : float
        J_eq, kg m^2: servo-side equivalent inertia at the load shaft, including
        the flexible-joint chassis. Paper Sec. 6: 0.00258.
    link_inertia : float
        J_arm, kg m^2: link inertia about its pivot. Paper Sec. 6: 0.00352.
    armature_resistance : float
        R_m, Ohm. Paper Sec. 6 / SRV02 manual: 2.6.
    viscous_damping : float
        B_eq, N m s/rad, viscous damping at the load shaft. Not printed in the
        paper; 0.004 reproduces F1 = 28.24 together with K_m.
    armature_inductance : float
        L_m, H. SRV02 manual: 0.18e-3 (electrical time constant 69 us). Used
        only when the builder's ``inductance`` switch is on.
    link_damping : float
        B_arm, N m s/rad, viscous damping of the link joint alpha.
        ``config_rotflex.m``: 0 (the paper's model has none either).
    link_mass : float
        kg, mass of the main arm (``config_rotflex.m``: 0.064). Places the
        link's centre of mass; does not change J_arm.
    link_length : float
        m, main-arm length 11.75 in (``config_rotflex.m``). Visual and centre
        of mass only.
    spring_rate : float
        K, N/m, rate of each of the two link springs (default spring 2 of
        ``config_rotflex.m``: 312.8).
    spring_free_length : float
        L, m, free length of each spring (1.25 in).
    spring_initial_tension : float
        F_r, N, initial tension of each spring (1.33 N).
    hub_anchor_distance : float
        d, m, distance of the chassis (hub) spring anchors from the pivot
        along the arm direction (position B, 1.00 in).
    arm_anchor_distance : float
        R, m, distance of the arm spring anchor from the pivot (position 2,
        3.5 in).
    anchor_offset : float
        r, m, lateral offset of the two hub anchors from the arm line
        (1.25 in).
    input_gain : float
        Dimensionless factor on the commanded voltage before the motor: the
        amplifier's gain (Quanser's VoltPAQ: 1) times the error of the motor's
        torque constant that its back-EMF constant does not share. It scales the
        torque per volt of command (and of a matched disturbance, which enters
        like the input, eq. 41), not the back-EMF damping. 1 in both sets; the
        quantity ``udesmc identify`` fits as ``plant.parameters.input_gain``.
    """

    spring_stiffness: float = 1.248
    motor_efficiency: float = 0.69
    gearbox_efficiency: float = 0.90
    torque_constant: float = 0.00767
    back_emf_constant: float = 0.00767
    gear_ratio: float = 70.0
    servo_inertia: float = 0.00258
    link_inertia: float = 0.00352
    armature_resistance: float = 2.6
    viscous_damping: float = 0.004
    armature_inductance: float = 0.18e-3
    link_damping: float = 0.0
    link_mass: float = 0.064
    link_length: float = 11.75 * INCH
    spring_rate: float = 312.8
    spring_free_length: float = 1.25 * INCH
    spring_initial_tension: float = 1.33
    hub_anchor_distance: float = 1.00 * INCH
    arm_anchor_distance: float = 3.5 * INCH
    anchor_offset: float = 1.25 * INCH
    input_gain: float = 1.0

    def __post_init__(self):
        for name in _FIELD_NAMES:
            value = getattr(self, name)
            positive(name, value, allow_zero=name in _MAY_BE_ZERO)
            if name in _EFFICIENCIES and value > 1.0:
                raise ConfigError(f"{name} = {value!r} is not allowed; allowed: 0 < {name} <= 1")
        # The link's centre of mass sits at half its length; its own inertia about
        # the centre of mass must stay positive (builder, explicit inertial).
        if self.link_mass * (self.link_length / 2) ** 2 >= self.link_inertia:
            raise ConfigError(
                f"link_inertia = {self.link_inertia!r} is not allowed; allowed: > link_mass * (link_length/2)^2"
                f" = {self.link_mass * (self.link_length / 2) ** 2!r}"
            )

    # ----------------------------------------------------------------- sets
    @classmethod
    def paper(cls) -> RigParameters:
        """Return the paper's set (Sec. 6; K_m and B_eq chosen to give F1 = 28.24)."""
        return cls()

    @classmethod
    def quanser(cls) -> RigParameters:
        """Return the vendor's set (SRV02 manual, ``config_srv02.m``, ``config_rotflex.m``).

        B_eq = 0.0015 (config code, high gear); J_eq = 2.08e-3 + 0.0005 (servo
        without load plus the flexible-joint module) = 2.58e-3; J_arm =
        m l^2 / 3 of the 0.064 kg, 11.75 in main arm; K_stiff from Quanser's
        closed-form spring formula with the default springs and anchors.
        """
        base = cls()
        arm = base.link_mass * base.link_length**2 / 3.0
        # The arm centre of mass at l/2 needs J_arm > m (l/2)^2: m l^2/3 > m l^2/4 holds.
        probe = dataclasses.replace(base, link_inertia=arm, viscous_damping=0.0015, servo_inertia=2.08e-3 + 0.0005)
        return dataclasses.replace(probe, spring_stiffness=probe.closed_form_spring_stiffness)

    # ------------------------------------------------------------- variants
    def scaled(self, **factors: float) -> RigParameters:
        """Return a copy with the named parameters multiplied by the given factors.

        Examples
        --------
        >>> RigParameters.paper().scaled(spring_stiffness=1.4, servo_inertia=0.6).servo_inertia
        0.001548

        Raises
        ------
        ConfigError
            For an unknown parameter name (the closest valid one is suggested),
            a non-finite factor, or a result outside the parameter's range.
        """
        names = [f.name for f in dataclasses.fields(self)]
        changes = {}
        for name, factor in factors.items():
            choice("parameter", name, names)
            factor = float(factor)
            if not math.isfinite(factor):
                raise ConfigError(f"scale factor for {name} = {factor!r} is not allowed; allowed: finite")
            changes[name] = getattr(self, name) * factor
        return dataclasses.replace(self, **changes)

    # ---------------------------------------------------- derived quantities
    @property
    def motor_torque_per_volt(self) -> float:
        """Load-shaft torque per volt of command at rest, g eta_m eta_g K_g K_t / R_m, in N m/V (g = ``input_gain``)."""
        return self.input_gain * self._torque_per_motor_volt

    @property
    def _torque_per_motor_volt(self) -> float:
        """Load-shaft torque per volt at the motor's terminals, eta_m eta_g K_g K_t / R_m, in N m/V."""
        return (
            self.motor_efficiency * self.gearbox_efficiency * self.gear_ratio * self.torque_constant
        ) / self.armature_resistance

    @property
    def back_emf_damping(self) -> float:
        """Back-EMF damping at the load shaft, eta_m eta_g K_g^2 K_t K_m / R_m, in N m s/rad (no input gain)."""
        return self._torque_per_motor_volt * self.gear_ratio * self.back_emf_constant

    @property
    def F1(self) -> float:  # noqa: N802 - the paper's symbol is the common name
        """F1 of Sec. 6, (eta_m eta_g K_t K_m K_g^2 + B_eq R_m)/(J_eq R_m), in 1/s (28.24)."""
        return (self.back_emf_damping + self.viscous_damping) / self.servo_inertia

    @property
    def F2(self) -> float:  # noqa: N802
        """F2 of Sec. 6 with K_g, not K_m (paper-errata item 2): eta_m eta_g K_t K_g/(J_eq R_m), rad/(V s^2) (49.70)."""
        return self.motor_torque_per_volt / self.servo_inertia

    @property
    def phase_variable_gain(self) -> float:
        """Input gain of the phase-variable model, K_stiff F2 / J_arm (17622; eq. 47 prints 10007)."""
        return self.spring_stiffness * self.F2 / self.link_inertia

    @property
    def closed_form_spring_stiffness(self) -> float:
        """Quanser's closed-form linear stiffness Ks of the two springs, in N m/rad.

        ``Ks = 2R/D^1.5 (D d - R r^2) F_r + 2R/D^1.5 (D^1.5 d - D L d + R r^2 L) K``
        with ``D = r^2 + (R - d)^2`` (``config_rotflex.m``). It is the second
        derivative at alpha = 0 of the potential of two springs from hub anchors
        (d, +-r) to an arm anchor at (R, 0).
        """
        d, R, r = self.hub_anchor_distance, self.arm_anchor_distance, self.anchor_offset
        L, F_r, K = self.spring_free_length, self.spring_initial_tension, self.spring_rate
        D = r**2 + (R - d) ** 2
        return 2 * R / D**1.5 * (D * d - R * r**2) * F_r + 2 * R / D**1.5 * (D**1.5 * d - D * L * d + R * r**2 * L) * K


#: the fields in declaration order, the order __post_init__ checks them in
_FIELD_NAMES = tuple(f.name for f in dataclasses.fields(RigParameters))


def disturbance_torque_per_volt(params: RigParameters | None = None) -> float:
    """Load-shaft torque, in N m, equivalent to one volt of matched disturbance.

    A disturbance d (volts) entering like the input, F2 (V + d) in eq. (41),
    is the torque ``d * disturbance_torque_per_volt(p)`` applied on joint
    ``theta`` (``data.joint("theta").qfrc_applied``): with the rig's mass matrix
    it gives theta'' = F2 d and alpha'' = -F2 d, exactly as in eq. (41).
    The back-EMF does not act on a disturbance, so this is eta_m eta_g K_g K_t / R_m.
    """
    return (params or RigParameters.paper()).motor_torque_per_volt
