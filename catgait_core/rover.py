"""The thesis rover (Tables 1-2, Fig. 1) as data, and its URDF generated from that data.

One source of truth: every number about the body and legs lives in `ROVER`; the URDF, the
kinematics and the rollout all read it. Leg order everywhere: FL, FR, HL, HR (index 0..3).

Frames (see docs/conventions.md): body frame x forward, y left, z up. Each leg is a planar 3-link
chain in its hip's sagittal (x-z) plane. URDF joints rotate about -y, so a positive joint angle
turns the distal link from +x towards +z, the same sense as the planar angles of `kinematics`. At all
joint angles zero every link hangs straight down (-z); the planar link angle is then -pi/2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LEG_NAMES: tuple[str, str, str, str] = ("FL", "FR", "HL", "HR")
JOINT_NAMES: tuple[str, ...] = tuple(f"{leg}_{j}" for leg in LEG_NAMES for j in ("hip", "knee", "ankle"))
GRAVITY = 9.81


@dataclass(frozen=True)
class LegGeometry:
    lengths: tuple[float, float, float]  # L1, L2, L3 [m] (DH a_j = L_j, alpha = d = 0)
    masses: tuple[float, float, float]  # [kg]


@dataclass(frozen=True)
class RoverModel:
    body_size: tuple[float, float, float] = (0.294, 0.153, 0.050)  # length, width, height [m]
    body_mass: float = 2.486  # [kg]
    front: LegGeometry = LegGeometry((0.150, 0.132, 0.075), (0.061, 0.139, 0.114))
    hind: LegGeometry = LegGeometry((0.135, 0.117, 0.095), (0.061, 0.139, 0.116))
    toe_radius: float = 0.010  # [m] contact sphere at the end of link 3
    link_radius: float = 0.008  # [m] visual only: legs collide with the ground through the toe only

    def leg(self, k: int) -> LegGeometry:
        return self.front if k < 2 else self.hind

    def hip_position(self, k: int) -> np.ndarray:
        """Hip of leg k in the body frame: the body's bottom corners (±L_B/2, ±W/2, -H/2)."""
        length, width, height = self.body_size
        sx = 1.0 if k < 2 else -1.0
        sy = 1.0 if k in (0, 2) else -1.0
        return np.array([sx * length / 2, sy * width / 2, -height / 2])

    @property
    def total_mass(self) -> float:
        return self.body_mass + 2 * sum(self.front.masses) + 2 * sum(self.hind.masses)


ROVER = RoverModel()


def joint_index(leg: int, joint: int) -> int:
    """PyBullet joint (and child link) index of joint 0..2 (hip, knee, ankle) of leg 0..3."""
    return 3 * leg + joint


TOE_LINKS: tuple[int, ...] = tuple(joint_index(k, 2) for k in range(4))


_LEG_RGBA = {True: "0.25 0.30 0.45 1", False: "0.20 0.45 0.35 1"}  # front legs blue-grey, hind green


def _box_inertia(m: float, a: float, b: float, c: float) -> tuple[float, float, float]:
    return (m * (b * b + c * c) / 12, m * (a * a + c * c) / 12, m * (a * a + b * b) / 12)


def urdf(model: RoverModel = ROVER) -> str:
    """The rover's URDF, generated from `model`. Thin-rod inertias for the leg links."""
    length, width, height = model.body_size
    ixx, iyy, izz = _box_inertia(model.body_mass, length, width, height)
    out = [
        '<?xml version="1.0"?>',
        '<robot name="catgait_rover">',
        '  <link name="body">',
        f'    <inertial><origin xyz="0 0 0"/><mass value="{model.body_mass}"/>'
        f'<inertia ixx="{ixx:.9g}" ixy="0" ixz="0" iyy="{iyy:.9g}" iyz="0" izz="{izz:.9g}"/></inertial>',
        f'    <visual><geometry><box size="{length} {width} {height}"/></geometry>'
        '<material name="body"><color rgba="0.90 0.55 0.20 1"/></material></visual>',
        f'    <collision><geometry><box size="{length} {width} {height}"/></geometry></collision>',
        "  </link>",
    ]
    for k, leg in enumerate(LEG_NAMES):
        geo = model.leg(k)
        parent = "body"
        origin = model.hip_position(k)
        for j, part in enumerate(("upper", "lower", "foot")):
            link = f"{leg}_{part}"
            L, m = geo.lengths[j], geo.masses[j]
            i_perp = m * L * L / 12
            i_axis = 0.5 * m * model.link_radius**2
            out += [
                f'  <joint name="{JOINT_NAMES[3 * k + j]}" type="revolute">',
                f'    <parent link="{parent}"/><child link="{link}"/>',
                f'    <origin xyz="{origin[0]:.9g} {origin[1]:.9g} {origin[2]:.9g}" rpy="0 0 0"/>',
                '    <axis xyz="0 -1 0"/>',
                '    <limit lower="-3.14159" upper="3.14159" effort="1000" velocity="1000"/>',
                "  </joint>",
                f'  <link name="{link}">',
                f'    <inertial><origin xyz="0 0 {-L / 2:.9g}"/><mass value="{m}"/>'
                f'<inertia ixx="{i_perp:.9g}" ixy="0" ixz="0" iyy="{i_perp:.9g}" iyz="0" izz="{i_axis:.9g}"/>'
                "</inertial>",
                f'    <visual><origin xyz="0 0 {-L / 2:.9g}"/><geometry>'
                f'<cylinder radius="{model.link_radius}" length="{L}"/></geometry>'
                f'<material name="{"front" if k < 2 else "hind"}_leg"><color rgba="{_LEG_RGBA[k < 2]}"/></material>'
                "</visual>",
            ]
            if j == 2:
                out += [
                    f'    <visual><origin xyz="0 0 {-L:.9g}"/><geometry>'
                    f'<sphere radius="{model.toe_radius}"/></geometry></visual>',
                    f'    <collision><origin xyz="0 0 {-L:.9g}"/><geometry>'
                    f'<sphere radius="{model.toe_radius}"/></geometry></collision>',
                ]
            out.append("  </link>")
            parent = link
            origin = np.array([0.0, 0.0, -L])
    out.append("</robot>")
    return "\n".join(out) + "\n"
