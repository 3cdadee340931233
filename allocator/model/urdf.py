"""URDF generation from a :class:`~allocator.model.vehicle.Vehicle`.

Tree: ``chassis`` -> for each caster i: ``steer_i`` (continuous, about z, at the
steering axis) -> ``steer_link_i`` -> ``roll_i`` (continuous, about y, at the
axle, b behind and ``steer_axis_drop`` below the steering axis) -> ``wheel_i``.
Positive ``roll_i`` drives the wheel forward along the caster's heading (+x of
``steer_link_i``). The chassis frame is the body frame L, at the height of the
steering joints. Wheels collide as spheres of radius r (see notes on DART
contact); visuals are cylinders.
"""

from __future__ import annotations

import numpy as np

from allocator.model.vehicle import Vehicle


def _inertial(mass: float, xyz: tuple, moment: tuple) -> str:
    ixx, iyy, izz = moment
    return (
        f'<inertial><origin xyz="{xyz[0]:.10g} {xyz[1]:.10g} {xyz[2]:.10g}" rpy="0 0 0"/>'
        f'<mass value="{mass:.10g}"/>'
        f'<inertia ixx="{ixx:.10g}" ixy="0" ixz="0" iyy="{iyy:.10g}" iyz="0" izz="{izz:.10g}"/>'
        f"</inertial>"
    )


def vehicle_urdf(vehicle: Vehicle, massless_casters: bool = False) -> str:
    """Return the URDF of ``vehicle``.

    Args:
        massless_casters: give steering links and wheels zero mass (their mass
            moves to the chassis) but keep their spin and vertical inertias.
            Used to check the reduced dynamics against the analytic formula.
    """
    inertia = vehicle.inertias
    r, b, drop = vehicle.wheel_radius, vehicle.caster_offset, vehicle.steer_axis_drop
    chassis_mass = vehicle.total_mass if massless_casters else inertia.chassis_mass
    wheel_mass = 0.0 if massless_casters else vehicle.wheel_mass
    link_mass = 0.0 if massless_casters else vehicle.steer_link_mass
    link_moment = (
        (0.0, 0.0, inertia.steer_link_moment[2]) if massless_casters else inertia.steer_link_moment
    )
    height = vehicle.chassis_height
    parts = [
        f'<?xml version="1.0"?>\n<robot name="{vehicle.name}">',
        '<link name="chassis">'
        + _inertial(chassis_mass, (0.0, 0.0, height / 2), inertia.chassis_moment)
        + f'<visual><origin xyz="0 0 {height / 2:.10g}"/><geometry>'
        f'<cylinder radius="{vehicle.platform_radius:.10g}" length="{height:.10g}"/>'
        "</geometry></visual></link>",
    ]
    for i, beta in enumerate(vehicle.caster_angles, start=1):
        x, y = vehicle.caster_distance * np.cos(beta), vehicle.caster_distance * np.sin(beta)
        parts += [
            f'<joint name="steer_{i}" type="continuous"><parent link="chassis"/>'
            f'<child link="steer_link_{i}"/><origin xyz="{x:.12g} {y:.12g} 0" rpy="0 0 0"/>'
            f'<axis xyz="0 0 1"/><limit effort="{vehicle.steer_torque_max:.10g}" velocity="1000"/>'
            "</joint>",
            f'<link name="steer_link_{i}">'
            + _inertial(link_mass, (-b / 2, 0.0, -drop / 2), link_moment)
            + "</link>",
            f'<joint name="roll_{i}" type="continuous"><parent link="steer_link_{i}"/>'
            f'<child link="wheel_{i}"/><origin xyz="{-b:.10g} 0 {-drop:.10g}" rpy="0 0 0"/>'
            f'<axis xyz="0 1 0"/><limit effort="{vehicle.roll_torque_max:.10g}" velocity="1000"/>'
            "</joint>",
            f'<link name="wheel_{i}">'
            + _inertial(wheel_mass, (0.0, 0.0, 0.0), inertia.wheel_moment)
            + f'<visual><origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/><geometry>'
            f'<cylinder radius="{r:.10g}" length="{vehicle.wheel_width:.10g}"/></geometry></visual>'
            + f'<collision><geometry><sphere radius="{r:.10g}"/></geometry></collision>'
            + "</link>",
        ]
    parts.append("</robot>\n")
    return "\n".join(parts)
