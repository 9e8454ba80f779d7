"""Write ``ur5_spray.urdf`` from the UR5 (CB3) DH parameters (run: python generate_urdf.py).

Derivation. Standard DH: T_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i). Regrouping the product
T_1 ... T_6 as  Tz(d_1) Rz(q_1) * prod_{i=2..6} [Tx(a_{i-1}) Rx(alpha_{i-1}) Tz(d_i) Rz(q_i)]
* Tx(a_6) Rx(alpha_6)  gives a URDF whose joint i has origin Tx(a_{i-1}) Rx(alpha_{i-1}) Tz(d_i)
(a_0 = alpha_0 = 0) and axis z. The child link frame of joint i is called L_i below; the DH link
i runs in L_i from the origin to (a_i, 0, 0). Collision and visual primitives are placed in L_i.

"Lateral" below is the direction of the shoulder/elbow/wrist-1 axes (DH z_1 = z_2 = z_3); the
lateral offsets of the real arm's tubes come from Universal Robots' ``ur_description``
(shoulder offset 0.13585 m, elbow offset -0.1197 m, wrist-1 offset 0.093 m; their sum with the
DH d_4 closes: 0.13585 - 0.1197 + 0.093 = 0.10915).
"""

from __future__ import annotations

import math
from pathlib import Path


PI = math.pi
# UR5 CB3, Universal Robots "DH parameters for calculations of kinematics and dynamics"
D = (0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823)
A = (0.0, -0.425, -0.39225, 0.0, 0.0, 0.0)
ALPHA = (PI / 2, 0.0, 0.0, PI / 2, -PI / 2, 0.0)
JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint", "wrist_3_joint")
LINKS = ("base", "shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link")
LIMIT = (2 * PI, 2 * PI, PI, 2 * PI, 2 * PI, 2 * PI)  # UR5 manual; elbow restricted to +-pi (self-collision)
EFFORT = (150.0, 150.0, 150.0, 28.0, 28.0, 28.0)  # UR5 manual, joint sizes 3/3/3/1/1/1 [N m]
VELOCITY = PI  # UR5 manual: 180 deg/s on every joint
MASS = (4.0, 3.7, 8.393, 2.275, 1.219, 1.219, 0.1879)  # UR dynamics table (base from ur_description)

SHOULDER_OFFSET, ELBOW_OFFSET = 0.13585, -0.1197
LAT_UPPER = SHOULDER_OFFSET  # lateral position of the upper-arm tube
LAT_FORE = SHOULDER_OFFSET + ELBOW_OFFSET  # 0.01615, lateral position of the forearm tube

# spray gun (ours): a straight gun on the flange, along flange +z
GUN_MOUNT_LEN, GUN_MOUNT_R = 0.02, 0.032
GUN_BODY_LEN, GUN_BODY_R = 0.095, 0.028
NOZZLE_LEN, NOZZLE_R = 0.025, 0.009
TCP_OFFSET = GUN_MOUNT_LEN + GUN_BODY_LEN + NOZZLE_LEN  # 0.14 m flange -> nozzle tip

Y_TO_Z = (PI / 2, 0.0, 0.0)  # rpy turning a cylinder (URDF: along z) to lie along y
X_TO_Z = (0.0, PI / 2, 0.0)  # ... to lie along x


def _f(v: float) -> str:
    s = f"{v:.12g}"
    return "0" if s in ("-0", "0") else s


def _origin(xyz, rpy=(0.0, 0.0, 0.0)) -> str:
    return f'<origin xyz="{" ".join(_f(v) for v in xyz)}" rpy="{" ".join(_f(v) for v in rpy)}"/>'


def _cyl(name: str, r: float, length: float, xyz, rpy, material: str, *, visual: bool = True) -> str:
    geo = f'<geometry><cylinder radius="{_f(r)}" length="{_f(length)}"/></geometry>'
    out = f'    <collision name="{name}">{_origin(xyz, rpy)}{geo}</collision>\n'
    if visual:
        out += f'    <visual name="{name}">{_origin(xyz, rpy)}{geo}<material name="{material}"/></visual>\n'
    return out


def _inertial(m: float, com=(0.0, 0.0, 0.0), r: float = 0.05) -> str:
    i = 0.4 * m * r * r  # a solid sphere: kinematics do not use it, dynamics need something valid
    return (
        f"    <inertial>{_origin(com)}<mass value=\"{_f(m)}\"/>"
        f'<inertia ixx="{_f(i)}" ixy="0" ixz="0" iyy="{_f(i)}" iyz="0" izz="{_f(i)}"/></inertial>\n'
    )


def _span(lo: float, hi: float) -> tuple[float, float]:
    """(centre, length) of a cylinder covering [lo, hi] along its axis."""
    return (lo + hi) / 2, hi - lo


def link_geometry() -> dict[str, str]:
    """Collision + visual primitives per link, in the link frames L_i (see module docstring)."""
    g: dict[str, str] = {}
    # base housing, DH frame 0, z up from the mounting plate
    c, ln = _span(0.0, 0.06)
    g["base"] = _cyl("base_housing", 0.075, ln, (0, 0, c), (0, 0, 0), "ur_grey")
    # shoulder: L_1 at height d1 on the pan axis; the lift axis (lateral) is L_1's -y
    c, ln = _span(-0.035, 0.075)
    s = _cyl("shoulder_pan_housing", 0.075, ln, (0, 0, c), (0, 0, 0), "ur_blue")
    c, ln = _span(0.0, LAT_UPPER + 0.065)
    s += _cyl("shoulder_lift_housing", 0.075, ln, (0, -c, 0), Y_TO_Z, "ur_grey")
    g["shoulder_link"] = s
    # upper arm: L_2 on the lift axis, lateral = +z, the arm runs along -x (a2 < 0) to the elbow
    c, ln = _span(A[1], 0.0)
    u = _cyl("upper_arm_tube", 0.054, ln, (c, 0, LAT_UPPER), X_TO_Z, "ur_silver")
    c, ln = _span(LAT_FORE - 0.045, LAT_UPPER + 0.055)
    u += _cyl("elbow_housing", 0.075, ln, (A[1], 0, c), (0, 0, 0), "ur_blue")
    g["upper_arm_link"] = u
    # forearm: L_3 on the elbow axis, tube at lateral LAT_FORE along -x (a3 < 0) to wrist 1
    c, ln = _span(A[2], 0.0)
    g["forearm_link"] = _cyl("forearm_tube", 0.04, ln, (c, 0, LAT_FORE), X_TO_Z, "ur_silver")
    # wrist 1: L_4 on the wrist-1 axis at lateral d4 (its z); the wrist-2 axis is L_4's -y
    c, ln = _span(LAT_FORE - 0.04 - D[3], 0.045)
    w1 = _cyl("wrist_1_housing", 0.045, ln, (0, 0, c), (0, 0, 0), "ur_blue")
    c, ln = _span(0.0, D[4] - 0.045)
    w1 += _cyl("wrist_1_neck", 0.04, ln, (0, -c, 0), Y_TO_Z, "ur_grey")
    g["wrist_1_link"] = w1
    # wrist 2: L_5 on the wrist-2 axis (its z) at d5 from the wrist-1 axis; wrist-3 axis is +y
    c, ln = _span(-0.045, 0.045)
    w2 = _cyl("wrist_2_housing", 0.045, ln, (0, 0, c), (0, 0, 0), "ur_blue")
    c, ln = _span(0.0, D[5] - 0.01)
    w2 += _cyl("wrist_3_housing", 0.045, ln, (0, c, 0), (-PI / 2, 0, 0), "ur_grey")
    g["wrist_2_link"] = w2
    # wrist 3: L_6 = DH frame 6 = tool0, flange plate just behind it
    c, ln = _span(-0.01, 0.0)
    g["wrist_3_link"] = _cyl("flange", 0.032, ln, (0, 0, c), (0, 0, 0), "ur_silver")
    return g


def build() -> str:
    geo = link_geometry()
    out = ['<?xml version="1.0"?>']
    out.append("<!-- Generated by generate_urdf.py from the UR5 (CB3) DH parameters; see README.md. -->")
    out.append('<robot name="ur5_spray">')
    for name, rgba in (
        ("ur_grey", "0.55 0.57 0.6 1"),
        ("ur_silver", "0.8 0.82 0.85 1"),
        ("ur_blue", "0.2 0.45 0.75 1"),
        ("gun_orange", "0.95 0.5 0.1 1"),
        ("nozzle_black", "0.12 0.12 0.12 1"),
    ):
        out.append(f'  <material name="{name}"><color rgba="{rgba}"/></material>')
    for i, link in enumerate(LINKS):
        out.append(f'  <link name="{link}">\n' + _inertial(MASS[i]) + geo[link] + "  </link>")
    for i, joint in enumerate(JOINTS):
        a_prev, alpha_prev = (A[i - 1], ALPHA[i - 1]) if i > 0 else (0.0, 0.0)
        # Tx(a) Rx(alpha) Tz(d): translation (a, -sin(alpha) d, cos(alpha) d), rotation Rx(alpha)
        xyz = (a_prev, -math.sin(alpha_prev) * D[i], math.cos(alpha_prev) * D[i])
        out.append(
            f'  <joint name="{joint}" type="revolute">{_origin(xyz, (alpha_prev, 0, 0))}'
            f'<parent link="{LINKS[i]}"/><child link="{LINKS[i + 1]}"/><axis xyz="0 0 1"/>'
            f'<limit lower="{_f(-LIMIT[i])}" upper="{_f(LIMIT[i])}" effort="{_f(EFFORT[i])}" '
            f'velocity="{_f(VELOCITY)}"/></joint>'
        )
    # tool0 = DH frame 6 = L_6 because a6 = alpha6 = 0 (kept explicit for other DH sets)
    out.append('  <link name="tool0"/>')
    out.append(
        f'  <joint name="wrist_3_link-tool0_fixed_joint" type="fixed">{_origin((A[5], 0, 0), (ALPHA[5], 0, 0))}'
        '<parent link="wrist_3_link"/><child link="tool0"/></joint>'
    )
    c1, l1 = _span(0.0, GUN_MOUNT_LEN)
    c2, l2 = _span(GUN_MOUNT_LEN, GUN_MOUNT_LEN + GUN_BODY_LEN)
    gun = _cyl("gun_mount", GUN_MOUNT_R, l1, (0, 0, c1), (0, 0, 0), "nozzle_black")
    gun += _cyl("gun_body", GUN_BODY_R, l2, (0, 0, c2), (0, 0, 0), "gun_orange")
    out.append('  <link name="spray_gun">\n' + _inertial(0.6, (0, 0, 0.06), 0.04) + gun + "  </link>")
    out.append(
        f'  <joint name="tool0-spray_gun_fixed_joint" type="fixed">{_origin((0, 0, 0))}'
        '<parent link="tool0"/><child link="spray_gun"/></joint>'
    )
    # nozzle: its own link so the collision check can give it its own clearance
    c3, l3 = _span(-NOZZLE_LEN, 0.0)
    noz = _cyl("nozzle", NOZZLE_R, l3, (0, 0, c3), (0, 0, 0), "nozzle_black")
    out.append('  <link name="nozzle">\n' + _inertial(0.05, (0, 0, c3), 0.01) + noz + "  </link>")
    out.append(
        f'  <joint name="spray_gun-nozzle_fixed_joint" type="fixed">{_origin((0, 0, TCP_OFFSET))}'
        '<parent link="spray_gun"/><child link="nozzle"/></joint>'
    )
    # tcp = nozzle tip, +z = spray direction = flange +z
    out.append('  <link name="tcp"/>')
    out.append(
        f'  <joint name="nozzle-tcp_fixed_joint" type="fixed">{_origin((0, 0, 0))}'
        '<parent link="nozzle"/><child link="tcp"/></joint>'
    )
    out.append("</robot>")
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    path = Path(__file__).with_name("ur5_spray.urdf")
    path.write_text(build(), encoding="utf-8")
    print(f"wrote {path}")
