"""The 3D scene of the rig: static geometry once, then the two rotations over time.

Rig geometry (:class:`RigGeometry`): theta and alpha both turn about the vertical axis
through the origin. In the chassis frame the springs' fixed ends sit at ``(d, +r)`` and
``(d, -r)``; both moving ends at ``(R, 0)`` in the link frame: the geometry behind
Quanser's stiffness formula with D = r^2 + (R - d)^2 (Quanser, ``config_rotflex.m`` of
the Rotary Flexible Joint courseware; the values and their sources are tabulated in
``docs/rig-parameters.md`` and ``models/rotflex/README.md``). Only the anchor distances
and the arm length are Quanser's; the other sizes are plausible, not measured.

The link is drawn at theta + g alpha with the deflection gain g (``run.deflection_gain``):
the true deflection of the default run (about 5e-4 rad) is far below a pixel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from udesmc.errors import ConfigError

__all__ = ["RigGeometry", "spring_strips", "z_quaternions", "log_static_scene", "send_scene"]

_INCH = 0.0254


@dataclass(frozen=True)
class RigGeometry:
    """Dimensions of the rig's 3D scene, in metres.

    Attributes
    ----------
    base_size : tuple of float
        Full size (x, y, z) of the fixed base box (the SRV02 servo body), m; its bottom
        face is at z = 0, centred on the rotation axis.
    chassis_radius : float
        Radius of the flexible-joint module, drawn as a cylinder on the load gear, m.
        Must enclose the spring anchors, i.e. exceed sqrt(d^2 + r^2) = 0.041 m.
    chassis_height : float
        Height of that cylinder, m; it sits on top of the base.
    link_length : float
        Length of the link arm from the pivot, m (11.75 in).
    link_width, link_thickness : float
        Cross-section of the link arm, m.
    hub_anchor_distance : float
        d: distance along the arm direction from the pivot to the springs' fixed ends on
        the chassis, m (1.00 in, hub anchor B).
    arm_anchor_distance : float
        R: distance from the pivot to the springs' ends on the arm, m (3.5 in, anchor 2).
    fixed_offset : float
        r: lateral offset of the fixed ends (one spring at +r, one at -r), m (1.25 in).
    pivot_height : float
        z of the link plane (link centre and spring lines), m.
    """

    base_size: tuple[float, float, float] = (0.15, 0.10, 0.10)
    chassis_radius: float = 0.045
    chassis_height: float = 0.03
    link_length: float = 11.75 * _INCH
    link_width: float = 0.5 * _INCH
    link_thickness: float = 0.125 * _INCH
    hub_anchor_distance: float = 1.00 * _INCH
    arm_anchor_distance: float = 3.5 * _INCH
    fixed_offset: float = 1.25 * _INCH
    pivot_height: float = 0.135

    def __post_init__(self):
        size = np.asarray(self.base_size, dtype=float)
        if size.shape != (3,) or not np.all(np.isfinite(size) & (size > 0)):
            raise ConfigError(
                f"RigGeometry.base_size = {self.base_size!r} is not allowed; allowed: three finite lengths > 0"
            )
        for name in (
            "chassis_radius",
            "chassis_height",
            "link_length",
            "link_width",
            "link_thickness",
            "hub_anchor_distance",
            "arm_anchor_distance",
            "fixed_offset",
            "pivot_height",
        ):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"RigGeometry.{name} = {value!r} is not allowed; allowed: a finite length > 0")

    @property
    def reach(self) -> float:
        """Radius of the disc the rig can sweep (link tip or base corner), m."""
        bx, by, _ = self.base_size
        return max(self.link_length, math.hypot(bx / 2, by / 2))


def z_quaternions(angle: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions (x, y, z, w) of rotations by ``angle`` about the z axis."""
    q = np.zeros((angle.size, 4))
    q[:, 2] = np.sin(0.5 * angle)
    q[:, 3] = np.cos(0.5 * angle)
    return q


def spring_strips(theta: np.ndarray, link_angle: np.ndarray, g: RigGeometry) -> np.ndarray:
    """(N, 2, 2, 3) world coordinates of the two springs' ends at each sample.

    ``link_angle`` is the absolute angle of the link (theta + drawn deflection).
    """
    d, r, big_r, z = g.hub_anchor_distance, g.fixed_offset, g.arm_anchor_distance, g.pivot_height
    c, s = np.cos(theta), np.sin(theta)
    arm_end = np.stack([big_r * np.cos(link_angle), big_r * np.sin(link_angle), np.full_like(link_angle, z)], axis=-1)
    strips = np.empty((theta.size, 2, 2, 3))
    for k, side in enumerate((+1.0, -1.0)):
        # Fixed end (d, side*r) in the chassis frame, rotated by theta.
        strips[:, k, 0, 0] = d * c - side * r * s
        strips[:, k, 0, 1] = d * s + side * r * c
        strips[:, k, 0, 2] = z
        strips[:, k, 1] = arm_end
    return strips


def log_static_scene(rec, root: str, g: RigGeometry) -> None:
    """Log the rig's static geometry below the entity ``root`` (static rows only)."""
    try:
        parts = _static_scene(g)
    except TypeError:  # a geometry that cannot be hashed (base_size given as a list): built for this call only
        parts = _static_scene.__wrapped__(g)
    for path, archetype in parts:
        rec.log(f"{root}{path}", archetype, static=True)


@lru_cache(maxsize=16)
def _static_scene(g: RigGeometry) -> tuple[tuple[str, object], ...]:
    """Return (entity path below the rig root, archetype) of the static geometry, once per process per geometry."""
    import rerun as rr

    base_x, base_y, base_z = g.base_size
    # Anchor points as static children: they turn with their parent's transform, which
    # also makes the chassis's rotation visible (a cylinder turning about its axis is not).
    d, r, z = g.hub_anchor_distance, g.fixed_offset, g.pivot_height
    return (
        ("", rr.ViewCoordinates.RIGHT_HAND_Z_UP),
        (
            "/base",
            rr.Boxes3D(
                half_sizes=[[base_x / 2, base_y / 2, base_z / 2]],
                centers=[[0.0, 0.0, base_z / 2]],
                colors=[[90, 90, 105]],
                fill_mode="solid",
            ),
        ),
        (
            "/chassis",
            rr.Cylinders3D(
                lengths=[g.chassis_height],
                radii=[g.chassis_radius],
                centers=[[0.0, 0.0, base_z + g.chassis_height / 2]],
                colors=[[170, 170, 180]],
                fill_mode="solid",
            ),
        ),
        (
            "/link",
            rr.Boxes3D(
                half_sizes=[[g.link_length / 2, g.link_width / 2, g.link_thickness / 2]],
                centers=[[g.link_length / 2, 0.0, g.pivot_height]],
                colors=[[220, 70, 40]],
                fill_mode="solid",
            ),
        ),
        ("/chassis/anchors", rr.Points3D([[d, r, z], [d, -r, z]], radii=[0.004], colors=[[240, 200, 40]])),
        ("/link/anchor", rr.Points3D([[g.arm_anchor_distance, 0.0, z]], radii=[0.004], colors=[[240, 200, 40]])),
        ("/springs", rr.LineStrips3D.from_fields(radii=[0.002], colors=[[240, 200, 40]])),
    )


def send_scene(
    rec, root: str, time: np.ndarray, theta: np.ndarray, alpha: np.ndarray, g: RigGeometry, gain: float, timeline: str
) -> None:
    """Send the chassis and link rotations and the springs at ``time``, in one record batch."""
    from udesmc.recording import columns

    if time.size == 0:
        return
    link_angle = theta + gain * alpha
    strips = spring_strips(theta, link_angle, g)
    rec.send_record_batch(
        columns.batch(
            [
                columns.time_field(timeline),
                columns.quaternion_field(f"{root}/chassis"),
                columns.quaternion_field(f"{root}/link"),
                columns.strips_field(f"{root}/springs"),
            ],
            [
                columns.time_array(time),
                columns.quaternion_array(z_quaternions(theta)),
                columns.quaternion_array(z_quaternions(link_angle)),
                columns.strips_array(strips),
            ],
        )
    )
