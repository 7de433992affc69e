"""The MJCF (MuJoCo) model of the twin-body system, generated from :class:`TwinBodyParams`.

Kinematic tree (paper Sec. II, Fig. 1-2)::

    world
    └── L        free joint "root" (quaternion: no Euler singularity); body frame = L's centre of mass,
        │        X along the width, Y along the length, Z through the thickness
        └── R    frame at the joint O_J = (0, l/2, 0) in L; hinge "theta_R1" about X_L, then hinge
                 "theta_R2" about the rotated Y axis (Y_R): R_LR = Rx(θR1)·Ry(θR2), Eq. (3).
                 R's centre of mass is (0, l/2, 0) in R's frame, so θR1 = 0 is open flat and θR1 = π
                 closed (the two centres of mass coincide: the bodies never collide with each other).

Two motors ``tau_x`` (drives θR1) and ``tau_y`` (drives θR2) take torques in N·m within ±tau_max;
with a ``motor_time_constant`` the applied torque follows the command as a first-order lag (MuJoCo's
``filter`` actuator dynamics, integrated by RK4 with the rest: the torque is the actuator's activation state).
The only other force is gravity; a ground plane catches the device at z = 0.
"""

from __future__ import annotations

import mujoco

from twinbody_gym.params import VERTEX_SIGNS, TwinBodyParams, half_sizes, plate_vertices  # noqa: F401  (re-exported)

#: Names that are part of the public contract of the model.
BODY_NAMES = ("L", "R")
HINGE_NAMES = ("theta_R1", "theta_R2")
ACTUATOR_NAMES = ("tau_x", "tau_y")
FLOOR_NAME = "floor"


#: Sign pattern of each of a plate's 8 vertices, (±1, ±1, ±1) along (X, Y, Z).
def _fmt(*values: float) -> str:
    return " ".join(f"{v:.12g}" for v in values)


def build_mjcf(params: TwinBodyParams, motor_time_constant: float = 0.0) -> str:
    """The MJCF XML string of the twin-body system for ``params`` (motors with a first-order lag of
    ``motor_time_constant`` seconds; 0: the torque applied at once)."""
    p = params
    half = (p.width / 2, p.length / 2, p.thickness / 2)
    c = p.com_offset
    inertia = _fmt(*p.inertia)
    r1lo, r1hi = p.theta_R1_range
    r2lo, r2hi = p.theta_R2_range
    # RK4: the free flight is smooth, so a fourth-order integrator keeps angular momentum and the
    # landing orientation accurate at a 1 ms step (see the step-halving test and docs/report.md, "Known limits").
    return f"""<mujoco model="twinbody">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{p.timestep:.12g}" integrator="RK4" gravity="0 0 {-p.gravity:.12g}"
          viscosity="0" density="0"/>
  <visual>
    <global offwidth="640" offheight="480"/>
    <headlight ambient="0.25 0.25 0.25" diffuse="0.4 0.4 0.4" specular="0.1 0.1 0.1"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.84 0.86" rgb2="0.68 0.7 0.72"
             width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="40 40" reflectance="0.1"/>
    <material name="L" rgba="0.15 0.35 0.8 1"/>
    <material name="R" rgba="0.85 0.4 0.15 1"/>
    <material name="battery" rgba="0.1 0.1 0.1 1"/>
  </asset>
  <worldbody>
    <light pos="0 0 3" dir="0.3 0.2 -1" directional="true" diffuse="0.5 0.5 0.5"/>
    <geom name="{FLOOR_NAME}" type="plane" size="10 10 0.1" material="grid"/>
    <body name="L" pos="0 0 1">
      <freejoint name="root"/>
      <!-- follows the device's centre of mass at a fixed offset, looking down at it and the ground -->
      <camera name="track" mode="trackcom" pos="0.22 -0.22 0.3" xyaxes="0.7071 0.7071 0 -0.4908 0.4908 0.7199"/>
      <inertial pos="0 0 0" mass="{p.mass:.12g}" diaginertia="{inertia}"/>
      <geom name="L" type="box" size="{_fmt(*half)}" material="L" mass="0"/>
      <!-- a thin dark patch marks the battery face (-Z_L); visual only -->
      <site name="L_battery" type="box" size="{_fmt(half[0] * 0.8, half[1] * 0.8, 0.0004)}"
            pos="0 0 {-half[2]:.12g}" material="battery"/>
      <body name="R" pos="0 {c:.12g} 0">
        <joint name="theta_R1" type="hinge" axis="1 0 0" range="{r1lo:.12g} {r1hi:.12g}"
               damping="{p.joint_damping:.12g}"/>
        <joint name="theta_R2" type="hinge" axis="0 1 0" range="{r2lo:.12g} {r2hi:.12g}"
               damping="{p.joint_damping:.12g}"/>
        <inertial pos="0 {c:.12g} 0" mass="{p.mass:.12g}" diaginertia="{inertia}"/>
        <geom name="R" type="box" size="{_fmt(*half)}" pos="0 {c:.12g} 0" material="R" mass="0"/>
      </body>
    </body>
  </worldbody>
  <contact>
    <exclude body1="L" body2="R"/>
  </contact>
  <actuator>
{_motors(p, motor_time_constant)}
  </actuator>
</mujoco>
"""


def _motors(p: TwinBodyParams, time_constant: float) -> str:
    limits = f'ctrlrange="{-p.tau_max:.12g} {p.tau_max:.12g}"'
    if time_constant <= 0:
        return "\n".join(f'    <motor name="{a}" joint="{j}" {limits}/>' for a, j in zip(ACTUATOR_NAMES, HINGE_NAMES))
    return "\n".join(
        f'    <general name="{a}" joint="{j}" {limits} dyntype="filter" dynprm="{time_constant:.12g}" gainprm="1"/>'
        for a, j in zip(ACTUATOR_NAMES, HINGE_NAMES)
    )


def build_model(params: TwinBodyParams, motor_time_constant: float = 0.0) -> mujoco.MjModel:
    """Compile the MJCF of ``params`` into an ``MjModel`` (see :func:`build_mjcf`)."""
    return mujoco.MjModel.from_xml_string(build_mjcf(params, motor_time_constant))
