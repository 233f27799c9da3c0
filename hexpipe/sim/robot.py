"""The Fire Ant hexapod (head and tail removed) as a MuJoCo model, generated from one parameter set.

Every number of the robot lives in :class:`RobotParams`; :func:`build_mjcf` turns it into MJCF text and
:func:`build_model` into an ``mujoco.MjModel``. Joint zero is the *nominal pose* (the centre of each
joint's travel), so a joint's ``qpos`` is directly the thesis's "nominal angle".

Geometry (SPEC §2): body panels 227 mm × 170 mm; legs at the four corners and the middle of the long
sides; front and rear legs angled 40° from sideways. Each leg: hip (yaw about the body's vertical axis),
knee and ankle (both pitch in the leg's vertical plane; positive = up), links coxa 45 mm, femur 120 mm,
tibia 220 mm (385 mm straightened). Total mass 0.80 kg body + 6 × 0.115 kg legs = 1.49 kg.

Leg order (used everywhere: joints, actuators, CPG oscillators, observations, actions) goes round the
body, so that the thesis's alternating tripod groups {1, 3, 5} / {2, 4, 6} are true tripods:

    1 LF (left front), 2 LM, 3 LR, 4 RR (right rear), 5 RM, 6 RF

Only the leg tips (rubber spheres) and the body collide with the ground, never the legs with each
other; the joint ranges keep the links clear of the ground in normal walking.

Servo (SPEC §2): the commanded angle is smoothed by two cascaded first-order low-pass filters
(τ = 0.05 s, done by the env at the physics rate) and tracked by a stiff position actuator
(kp, kv, torque limit); the actuator force is the joint torque.
"""

from __future__ import annotations

import dataclasses
import math
from functools import lru_cache

LEG_NAMES: tuple[str, ...] = ("LF", "LM", "LR", "RR", "RM", "RF")
JOINT_KINDS: tuple[str, ...] = ("hip", "knee", "ankle")
JOINT_NAMES: tuple[str, ...] = tuple(f"{leg}_{kind}" for leg in LEG_NAMES for kind in JOINT_KINDS)
TIP_NAMES: tuple[str, ...] = tuple(f"{leg}_tip" for leg in LEG_NAMES)


@dataclasses.dataclass(frozen=True)
class RobotParams:
    """Geometry, masses, servo and contact parameters of the hexapod (SI units)."""

    body_length: float = 0.227
    """Body panel length along x (m)."""
    body_width: float = 0.170
    """Body panel width along y (m)."""
    body_thickness: float = 0.040
    """Body box thickness (m)."""
    body_mass: float = 0.80
    """Body mass incl. electronics and battery (kg)."""
    coxa: float = 0.045
    """Hip-to-knee link length (m)."""
    femur: float = 0.120
    """Knee-to-ankle link length (m)."""
    tibia: float = 0.220
    """Ankle-to-tip link length (m)."""
    link_masses: tuple[float, float, float] = (0.020, 0.035, 0.050)
    """Coxa, femur, tibia masses (kg); the tip adds ``tip_mass``."""
    tip_mass: float = 0.010
    """Rubber foot mass (kg)."""
    tip_radius: float = 0.010
    """Rubber foot sphere radius (m)."""
    link_radius: float = 0.008
    """Capsule radius of the leg links (m), visual and inertial only."""
    corner_leg_angle: float = math.radians(40.0)
    """Front and rear legs point this far from sideways towards the front/rear (rad)."""
    nominal_knee: float = 0.8
    """Knee angle of the nominal pose, femur above horizontal (rad)."""
    nominal_ankle: float = -2.0
    """Ankle angle of the nominal pose, relative to the femur (rad)."""
    joint_range: tuple[float, float, float] = (0.30, 0.50, 0.275)
    """Hip, knee, ankle travel either side of the nominal pose (rad); also the observation scale."""
    kp: float = 15.0
    """Position-servo stiffness (N·m/rad)."""
    kv: float = 0.3
    """Position-servo damping (N·m·s/rad)."""
    torque_limit: float = 1.5
    """Servo torque limit (N·m)."""
    joint_damping: float = 0.02
    """Passive joint damping (N·m·s/rad): gearbox losses."""
    armature: float = 0.002
    """Reflected rotor inertia of the servo gearbox (kg·m²)."""
    friction: float = 0.9
    """Sliding friction coefficient, rubber tip on the floor."""
    contact_solref: tuple[float, float] = (0.02, 1.0)
    """MuJoCo contact time constant (s) and damping ratio (MuJoCo's default: rubber-like, ≥ 8 physics steps)."""
    timestep: float = 0.0025
    """Physics step (s)."""

    @property
    def total_mass(self) -> float:
        return self.body_mass + 6 * (sum(self.link_masses) + self.tip_mass)

    @property
    def leg_length(self) -> float:
        return self.coxa + self.femur + self.tibia

    def leg_mounts(self) -> list[tuple[float, float, float]]:
        """(x, y, yaw) of each hip in the body frame, in :data:`LEG_NAMES` order."""
        hx, hy = self.body_length / 2, self.body_width / 2
        a = self.corner_leg_angle
        left, right = math.pi / 2, -math.pi / 2
        return [
            (hx, hy, left - a),  # LF
            (0.0, hy, left),  # LM
            (-hx, hy, left + a),  # LR
            (-hx, -hy, right - a),  # RR
            (0.0, -hy, right),  # RM
            (hx, -hy, right + a),  # RF
        ]

    def nominal_tip(self) -> tuple[float, float]:
        """Horizontal reach from the hip and height of the tip centre below the hip (m) in the nominal pose."""
        k, a = self.nominal_knee, self.nominal_knee + self.nominal_ankle
        reach = self.coxa + self.femur * math.cos(k) + self.tibia * math.cos(a)
        drop = -(self.femur * math.sin(k) + self.tibia * math.sin(a))
        return reach, drop

    def stand_height(self) -> float:
        """Body-centre height (m) with all six tips touching the floor in the nominal pose."""
        return self.nominal_tip()[1] + self.tip_radius


def _f(v: float) -> str:
    return f"{v:.6g}"


def build_mjcf(p: RobotParams = RobotParams(), terrain: tuple | None = None, touch_samples: int = 0) -> str:
    """MJCF text of the hexapod on a flat floor, or (``terrain`` = (x0, rx, ry, nrow, ncol, elevation),
    m and grid points) on a heightfield centred at (x0, 0) whose heights the env fills in.

    ``touch_samples`` > 0 gives each tip's touch sensor a history of that many physics steps (MuJoCo's
    ``nsample``, no delay: the simulation is unaffected), from which the env latches a control step's
    contacts in one call."""
    touch_history = f' nsample="{int(touch_samples)}"' if touch_samples > 0 else ""
    legs = []
    m_coxa, m_femur, m_tibia = p.link_masses
    r_hip, r_knee, r_ankle = p.joint_range
    for name, (mx, my, yaw) in zip(LEG_NAMES, p.leg_mounts()):
        legs.append(
            f"""
      <body name="{name}_coxa" pos="{_f(mx)} {_f(my)} 0" euler="0 0 {_f(yaw)}">
        <joint name="{name}_hip" axis="0 0 1" range="{_f(-r_hip)} {_f(r_hip)}"/>
        <geom class="link" fromto="0 0 0 {_f(p.coxa)} 0 0" mass="{_f(m_coxa)}"/>
        <body name="{name}_femur" pos="{_f(p.coxa)} 0 0" euler="0 {_f(-p.nominal_knee)} 0">
          <joint name="{name}_knee" axis="0 -1 0" range="{_f(-r_knee)} {_f(r_knee)}"/>
          <geom class="link" fromto="0 0 0 {_f(p.femur)} 0 0" mass="{_f(m_femur)}"/>
          <body name="{name}_tibia" pos="{_f(p.femur)} 0 0" euler="0 {_f(-p.nominal_ankle)} 0">
            <joint name="{name}_ankle" axis="0 -1 0" range="{_f(-r_ankle)} {_f(r_ankle)}"/>
            <geom class="link" fromto="0 0 0 {_f(p.tibia)} 0 0" mass="{_f(m_tibia)}"/>
            <geom name="{name}_tip" class="tip" pos="{_f(p.tibia)} 0 0" mass="{_f(p.tip_mass)}"/>
            <site name="{name}_tip" pos="{_f(p.tibia)} 0 0" size="{_f(p.tip_radius * 1.5)}"/>
          </body>
        </body>
      </body>"""
        )
    actuators = []
    for name, rng in zip(JOINT_NAMES, p.joint_range * 6):
        actuators.append(
            f'    <position name="{name}" joint="{name}" kp="{_f(p.kp)}" kv="{_f(p.kv)}" '
            f'ctrlrange="{_f(-rng)} {_f(rng)}" forcerange="{_f(-p.torque_limit)} {_f(p.torque_limit)}"/>'
        )
    z0 = p.stand_height() + 0.02
    sr = f"{_f(p.contact_solref[0])} {_f(p.contact_solref[1])}"
    contact = f'contype="0" conaffinity="1" friction="{_f(p.friction)} 0.005 0.0001" solref="{sr}"'
    floor = f'<geom name="floor" type="plane" size="0 0 0.05" material="grid" {contact}/>'
    hfield = ""
    if terrain is not None:
        x0, rx, ry, nrow, ncol, elevation = terrain
        hfield = (
            f'\n    <hfield name="terrain" nrow="{int(nrow)}" ncol="{int(ncol)}" '
            f'size="{_f(rx)} {_f(ry)} {_f(elevation)} 0.05"/>'
        )
        floor = f'<geom name="floor" type="hfield" hfield="terrain" pos="{_f(x0)} 0 0" material="grid" {contact}/>'

    return f"""<mujoco model="fire_ant_hexapod">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{_f(p.timestep)}" integrator="implicitfast" cone="pyramidal"/>
  <size memory="2M"/>
  <visual><global offwidth="640" offheight="480"/></visual>
  <default>
    <joint type="hinge" damping="{_f(p.joint_damping)}" armature="{_f(p.armature)}" limited="true"/>
    <position forcelimited="true" ctrllimited="true"/>
    <default class="link">
      <geom type="capsule" size="{_f(p.link_radius)}" contype="0" conaffinity="0" rgba="0.15 0.15 0.15 1"/>
    </default>
    <default class="tip">
      <geom type="sphere" size="{_f(p.tip_radius)}" contype="1" conaffinity="0" condim="3"
            friction="{_f(p.friction)} 0.005 0.0001" solref="{sr}" rgba="0.8 0.3 0.1 1"/>
    </default>
  </default>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.85 0.85 0.85" rgb2="0.7 0.7 0.7" width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true"/>{hfield}
  </asset>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    {floor}
    <body name="torso" pos="0 0 {_f(z0)}">
      <freejoint name="root"/>
      <camera name="track" mode="trackcom" pos="0 -1.2 0.8" xyaxes="1 0 0 0 0.55 0.83"/>
      <geom name="torso" type="box" size="{_f(p.body_length / 2)} {_f(p.body_width / 2)} {_f(p.body_thickness / 2)}"
            mass="{_f(p.body_mass)}" contype="1" conaffinity="0" rgba="0.2 0.35 0.7 1"/>
      <site name="imu" pos="0 0 0" size="0.01"/>{"".join(legs)}
    </body>
  </worldbody>
  <actuator>
{chr(10).join(actuators)}
  </actuator>
  <sensor>
    <velocimeter name="body_linvel" site="imu"/>
    <gyro name="body_gyro" site="imu"/>
{chr(10).join(f'    <touch name="{leg}_touch" site="{leg}_tip"{touch_history}/>' for leg in LEG_NAMES)}
  </sensor>
</mujoco>
"""


@lru_cache(maxsize=8)
def build_model(p: RobotParams = RobotParams(), touch_samples: int = 0):
    """Compiled ``mujoco.MjModel`` for ``p`` (cached: parameters are immutable)."""
    import mujoco

    return mujoco.MjModel.from_xml_string(build_mjcf(p, touch_samples=touch_samples))


def build_terrain_model(p: RobotParams, terrain: tuple, touch_samples: int = 0):
    """A compiled model on a heightfield (:func:`build_mjcf`'s ``terrain``); a new model each call, since
    the env writes its own heights into it."""
    import mujoco

    return mujoco.MjModel.from_xml_string(build_mjcf(p, terrain, touch_samples))
