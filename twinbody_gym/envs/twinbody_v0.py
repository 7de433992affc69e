"""The twin-body landing-posture environment (MuJoCo)."""

from __future__ import annotations

import dataclasses
import math
import os
import sys
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from twinbody_gym import posture
from twinbody_gym.cases import RANDOM_HEIGHT_RANGE, Drop, case_drop, drop_with_options, random_drop, resolve_target
from twinbody_gym.envs.ground import Ground
from twinbody_gym.model import ACTUATOR_NAMES, BODY_NAMES, build_model
from twinbody_gym.observation import Obs
from twinbody_gym.params import TwinBodyParams
from twinbody_gym.perturbations import EpisodeDraw, Perturbations, lagged_energy, sensed
from twinbody_gym.success import first_contact_on_face, landing_success
from twinbody_gym.targets import Target

DEFAULT_CAMERA_CONFIG = {"distance": 0.6, "elevation": -20.0, "azimuth": 135.0, "trackbodyid": 1, "lookat": np.zeros(3)}

_OPTION_KEYS = frozenset({"posture", "velocity", "height", "target"})
#: Episodes are truncated after this much flight (s), whatever the control rate: a 44 m drop, so
#: landing always comes first for the default heights.
MAX_FLIGHT_TIME = 3.0


class TwinBodyEnv(gym.Env):
    r"""
    ## Description

    A flip phone, modelled as the paper's twin-body system: two identical rectangular plates, the
    **L-body** and the **R-body**, joined at one short edge by a 2-DOF active joint
    (``θR1`` about ``X_L``, then ``θR2`` about ``Y_R``, Eq. 3). It is released at rest and falls
    freely; gravity exerts no torque about its centre of mass, so its total angular momentum stays
    zero. Only the two joint torques act, yet by moving the halves the L-body can be turned, like a
    falling cat. The goal: land with the L-body in the target posture, with all rates near zero,
    spending as little torque energy as possible (the paper's Eq. 31).

    ## Action Space

    ``Box(-1, 1, (2,), float32)``. Values outside ``[-1, 1]`` are clipped; a NaN or infinite action
    raises ``ValueError``. The torques are the action times ``tau_max``.

    | Num | Action                                   | Min | Max | Joint      | Unit        |
    |-----|------------------------------------------|-----|-----|------------|-------------|
    | 0   | ``τx / tau_max``, torque about ``X_L``   | -1  | 1   | theta_R1   | (N·m)/tau_max |
    | 1   | ``τy / tau_max``, torque about ``Y_R``   | -1  | 1   | theta_R2   | (N·m)/tau_max |

    ## Observation Space

    ``Box(low, high, (32,), float64)``, bounded by ±1 for the matrix entries (0-8, 22-30), [0, 1] for
    the flag (31), unbounded elsewhere: what a controller on the device can know (an IMU on the
    L-body integrated from the hold before the drop, two joint encoders, the drop time since
    release) and the target, so that one policy can serve several targets.

    | Num   | Observation                                                            | Unit   |
    |-------|------------------------------------------------------------------------|--------|
    | 0-8   | ``R_L``: L-body orientation (world-from-body matrix, row-major)        | -      |
    | 9-11  | ``ω_L``: L-body angular velocity in the L frame                        | rad/s  |
    | 12-14 | ``ω_R``: R-body angular velocity in the R frame                        | rad/s  |
    | 15-16 | ``θR1, θR2``: hinge angles                                             | rad    |
    | 17-18 | ``θ̇R1, θ̇R2``: hinge rates                                              | rad/s  |
    | 19    | height of the combined centre of mass above the ground                 | m      |
    | 20    | vertical speed of the centre of mass (negative falling)                | m/s    |
    | 21    | time to landing if the posture were frozen now                         | s      |
    | 22-30 | ``R_target``: a target L-body orientation (row-major)                  | -      |
    | 31    | 1 if the target is yaw-free (a face target), else 0                    | -      |

    ## Rewards

    Per step, ``reward = reward_energy + reward_posture``:

    - ``reward_energy = -τᵀ K τ · Δt``: torque energy, ``K = energy_weight`` (1/(N²·m²·s));
      by default ``K = I / (tau_max² · 1 s)``, so full torque on both motors through a 0.55 s fall
      costs 1.1.
    - ``reward_posture`` (landing step only) ``= -orientation_weight · e - velocity_weight · |ω|``:
      ``e`` the orientation error to the target (rad; plus the larger hinge angle error for a
      target that fixes the hinges, as the goals of ``TwinBody-Goal-v0`` can), ``|ω|`` the norm of
      ``[ω_L, ω_R, θ̇R1, θ̇R2]`` (rad/s).

    Both components, the torque energy in SI (``torque_energy``, N²·m²·s) and its running total are
    in ``info`` at every step.

    ## Starting State

    ``TwinBody-v0``: release height of the centre of mass uniform in ``height_range`` (0.5-1.8 m),
    L-body orientation uniform over SO(3), hinge angles uniform in their ranges, all velocities zero.
    ``TwinBody-Case1-v0`` / ``TwinBody-Case2-v0``: the paper's Table I, exactly. Any drop can be
    replayed with ``reset(options={"posture": q, "velocity": q̇, "height": h0, "target": t})``:
    ``q = [θL1, θL2, θL3, θR1, θR2]`` (rad, Eq. 11), ``q̇`` (rad/s, Euler-angle and hinge rates),
    ``h0`` (m), ``t`` a face name (``"back"``, ``"front"``...), ``"case1"``, ``"case2"`` or three
    angles ``θL1..3`` (rad). The centre of mass starts at rest over the origin.

    ## Episode End

    - Termination: the landing instant, the first contact of either body with the ground. The
      physics step that crosses the ground is re-integrated in secant steps to the touchdown
      instant (within about a microsecond), so the landing may fall inside a control step; no
      contact force ever acts.
    - Truncation: after ``max_flight_time`` seconds of flight (3 s, a drop of 44 m), whatever the
      control frequency; it never comes first from the default heights. (No ``TimeLimit`` wrapper
      is registered: ``gym.make(..., max_episode_steps=n)`` still adds one.)

    On the landing step ``info`` holds ``is_success`` (:func:`twinbody_gym.success.landing_success`),
    ``orientation_error_deg``, ``hinge_error_deg`` (0 unless the target fixes the hinges),
    ``omega_L`` and ``omega_R`` (angular speeds, rad/s), ``theta_R_dot`` (rad/s), ``max_rate``
    (rad/s), ``landing_time`` (s), ``contact_body`` (``"L"`` or ``"R"``), ``contact_faces`` (names
    of the faces that the first contact lies on), ``contact_feature``
    (``"face"``, ``"edge"`` or ``"corner"``: vertices within ``contact_tolerance`` of the lowest) and
    ``first_contact_on_face`` (:func:`twinbody_gym.success.first_contact_on_face`; ``None`` for an
    orientation target). Every earlier step has ``is_success = False``.

    A ``reset()`` that raises (a drop too low for its posture, a bad option) leaves no drop:
    ``step()`` raises until a reset succeeds.

    ## Arguments

    | Argument             | Default           | Meaning                                                     |
    |----------------------|-------------------|-------------------------------------------------------------|
    | ``case``             | ``None``          | 1 or 2: the paper's Table I drop instead of random drops    |
    | ``target``           | ``"back"``        | target of random drops (face name, ``"case1"``, 3 angles)   |
    | ``height_range``     | ``(0.5, 1.8)``    | release heights of random drops (m); low end above ``reach`` |
    | ``control_frequency``| ``100``           | decisions per second (Hz); must divide ``1/timestep``       |
    | ``energy_weight``    | ``None``          | ``K`` (2 numbers, 1/(N²·m²·s)); ``None``: ``1/tau_max²``    |
    | ``orientation_weight``| ``1.0``          | weight of the landing orientation error (1/rad)             |
    | ``velocity_weight``  | ``0.1``           | weight of the landing rates (s/rad)                         |
    | ``contact_tolerance``| ``1e-3``          | height band (m) that names the landing face/edge/corner     |
    | ``max_flight_time``  | ``3.0``           | truncation after this much flight (s)                       |
    | ``params``           | ``TwinBodyParams()`` | all physical parameters                                  |
    | ``**physics``        |                   | any :class:`TwinBodyParams` field, e.g. ``tau_max=2e-3``    |
    | ``perturbations``    | ``None``          | a :class:`~twinbody_gym.perturbations.Perturbations` (all off) |
    | ``release_spin``     | ``0``             | largest L-body body rate at release (rad/s; direction uniform) |
    | ``imu_orientation_noise`` | ``0``        | std of the observed ``R_L``'s error per step, per axis (rad) |
    | ``imu_orientation_bias``  | ``0``        | std of the observed ``R_L``'s error fixed per episode (rad)  |
    | ``imu_rate_noise``   | ``0``             | std of the observed ``ω_L``, ``ω_R`` noise per step (rad/s) |
    | ``imu_rate_bias``    | ``0``             | std of their offset fixed per episode (rad/s)               |
    | ``encoder_resolution`` | ``0``           | the observed hinge angles rounded to multiples of it (rad)  |
    | ``motor_time_constant`` | ``0``          | first-order lag of the applied torque behind the command (s) |
    | ``mass_spread``      | ``0``             | each body's mass times U(1 - s, 1 + s) per episode (-)      |
    | ``inertia_spread``   | ``0``             | each body's inertia times U(1 - s, 1 + s) per episode (-)   |
    | ``com_offset``       | ``0``             | each body's CoM shifted by U(-c, c) per axis per episode (m) |
    | ``render_mode``      | ``None``          | ``"human"``, ``"rgb_array"`` or ``"depth_array"``           |
    | ``width, height``    | ``480, 480``      | rendered image size (pixels)                                |
    | ``camera_name``      | ``"track"``       | camera that follows the centre of mass (``None``: free cam) |

    The perturbations (:mod:`twinbody_gym.perturbations`, ``TwinBody-Robust-v0`` turns them all on)
    are drawn from the env's generator after the drop, so a seed gives the same drop at every level;
    the model errors are in MuJoCo only (``params`` stays nominal, for the controllers), the sensor
    errors in the observation only (the landing info and the reward use the true state), and the
    torque energy is that of the applied torque.

    ## Version History

    - v0 (0.9.0): the perturbation arguments, all off by default. Results unchanged.
    - v0 (0.8.0): ``info["hinge_error_deg"]`` on the landing step (always 0: the targets of v0
      leave the hinges free). Results unchanged.
    - v0 (0.4.0): truncation after ``max_flight_time`` seconds by the env itself (was 300 steps of
      a registered ``TimeLimit``, wrong at other control rates); ``info["first_contact_on_face"]``;
      a failed ``reset()`` cannot be stepped; ``height_range`` must start above the device's reach;
      "released at rest" means every rate within ``twinbody_gym.cases.REST_TOLERANCE``. Results at
      the default settings are unchanged.
    - v0 (0.1.0): initial release.
    """

    metadata = {"render_modes": ["human", "rgb_array", "depth_array"], "render_fps": 100}

    def __init__(
        self,
        case: int | None = None,
        target: str | Any = "back",
        height_range: tuple[float, float] = RANDOM_HEIGHT_RANGE,
        control_frequency: float = 100.0,
        energy_weight: Any = None,
        orientation_weight: float = 1.0,
        velocity_weight: float = 0.1,
        contact_tolerance: float = 1e-3,
        max_flight_time: float = MAX_FLIGHT_TIME,
        params: TwinBodyParams | None = None,
        perturbations: Perturbations | dict[str, float] | None = None,
        render_mode: str | None = None,
        width: int = 480,
        height: int = 480,
        camera_name: str | None = "track",
        **physics: Any,
    ) -> None:
        named = {k: physics.pop(k) for k in list(physics) if k in Perturbations.names()}
        if isinstance(perturbations, dict):
            perturbations = Perturbations(**perturbations)
        self.perturbations = dataclasses.replace(perturbations or Perturbations(), **named)
        base = params or TwinBodyParams()
        self.params = base.replace(**physics) if physics else base
        p = self.params
        pert = self.perturbations
        # Masses and centres of mass off their nominal values move the device's CoM among its points.
        extra_reach = pert.mass_spread * p.length + math.sqrt(3.0) * pert.com_offset
        if case is not None and case not in (1, 2):
            raise ValueError(f"case must be 1, 2 or None, got {case!r}")
        self.case = case
        self.default_target: Target = case_drop(case).target if case else resolve_target(target)
        lo, hi = (float(v) for v in height_range)
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
            raise ValueError(f"height_range must be (low, high) with 0 < low <= high, got {height_range!r}")
        reach = p.reach + extra_reach
        if case is None and lo <= reach:  # a random posture can put a point of the device `reach` below its CoM
            raise ValueError(
                f"height_range low end {lo!r} m cannot hold the device: a random posture puts its lowest "
                f"point up to {reach:.4f} m below the centre of mass; use a low end above {reach:.4f} m"
            )
        if not (math.isfinite(max_flight_time) and max_flight_time > 0):
            raise ValueError(f"max_flight_time must be a finite number > 0 (s), got {max_flight_time!r}")
        self.max_flight_time = float(max_flight_time)
        self.height_range = (lo, hi)
        if not (math.isfinite(control_frequency) and control_frequency > 0):
            raise ValueError(f"control_frequency must be > 0, got {control_frequency!r}")
        frame_skip = round(1.0 / (control_frequency * p.timestep))
        if frame_skip < 1 or abs(frame_skip * p.timestep * control_frequency - 1.0) > 1e-9:
            raise ValueError(
                f"control_frequency {control_frequency!r} Hz must divide the physics rate 1/timestep = {1 / p.timestep:g} Hz"
            )
        self.frame_skip = frame_skip
        if energy_weight is None:
            energy_weight = np.full(2, 1.0 / p.tau_max**2)
        self.energy_weight = np.broadcast_to(np.asarray(energy_weight, dtype=float), (2,)).copy()
        self.energy_weight.flags.writeable = False
        if not np.all(np.isfinite(self.energy_weight)) or np.any(self.energy_weight < 0):
            raise ValueError(f"energy_weight must be finite and >= 0, got {energy_weight!r}")
        for name, value in (("orientation_weight", orientation_weight), ("velocity_weight", velocity_weight)):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        if not (math.isfinite(contact_tolerance) and contact_tolerance >= 0):
            raise ValueError(f"contact_tolerance must be finite and >= 0, got {contact_tolerance!r}")
        self.orientation_weight = float(orientation_weight)
        self.velocity_weight = float(velocity_weight)
        self.contact_tolerance = float(contact_tolerance)

        self.model = build_model(p, pert.motor_time_constant)
        self.model.vis.global_.offwidth = max(self.model.vis.global_.offwidth, width)
        self.model.vis.global_.offheight = max(self.model.vis.global_.offheight, height)
        self.data = mujoco.MjData(self.model)
        self._body_L, self._body_R = (self.model.body(name).id for name in BODY_NAMES)
        self._ground = Ground(self.model, self.data, p, self.contact_tolerance, extra_reach)
        m = self.model
        self._nominal_model = (m.body_mass.copy(), m.body_inertia.copy(), m.body_ipos.copy())
        self._draw = EpisodeDraw.none()  # until a reset draws
        self._noisy = pert.observation_noise

        self.metadata = {**self.metadata, "render_fps": round(control_frequency)}
        self.action_space = spaces.Box(-1.0, 1.0, shape=(len(ACTUATOR_NAMES),), dtype=np.float32)
        high = np.full(32, np.inf)
        high[0:9] = high[22:32] = 1.0  # rotation-matrix entries and the yaw-free flag
        low = -high
        low[31] = 0.0
        self.observation_space = spaces.Box(low, high, dtype=np.float64)

        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.render_mode = render_mode
        self._renderer_args = (width, height, camera_name)
        self.mujoco_renderer = None

        self.drop: Drop | None = None
        self.target: Target = self.default_target
        self._energy_total = 0.0
        self._landed = False
        self._obs = np.zeros(32)
        #: The last observation as it truly is, before the sensors' errors (the same array without them).
        self.true_observation = np.zeros(32)

    # ------------------------------------------------------------------ properties
    @property
    def dt(self) -> float:
        """Control period (s)."""
        return self.model.opt.timestep * self.frame_skip

    # ------------------------------------------------------------------ reset
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float64], dict]:
        super().reset(seed=seed)
        self.drop = None  # until this reset succeeds, step() refuses: no half-placed drop can be stepped
        options = dict(options or {})
        unknown = set(options) - _OPTION_KEYS
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; allowed: {sorted(_OPTION_KEYS)}")
        target = resolve_target(options["target"]) if "target" in options else self.default_target
        base = (
            case_drop(self.case) if self.case else random_drop(self.np_random, self.params, target, self.height_range)
        )
        drop = drop_with_options(base, options, target, self.params)
        # The perturbations after the drop: a seed gives the same drop at every level of them.
        self._draw = EpisodeDraw.draw(self.perturbations, self.np_random)
        if self.perturbations.release_spin > 0 and "velocity" not in options:
            euler_rates = posture.body_rates_to_euler_rates(drop.posture[:3], self._draw.spin)
            drop = dataclasses.replace(drop, velocity=np.r_[euler_rates, 0.0, 0.0])
        self._set_model_errors()
        self._ground.place(drop)
        self.drop, self.target = drop, drop.target
        self._obs[Obs.R_target] = self.target.R.ravel()
        self._obs[Obs.yaw_free] = float(self.target.yaw_free)
        self._energy_total = 0.0
        self._landed = False
        if self.render_mode == "human":
            self.render()
        info = {"height": self.drop.height, "posture": self.drop.posture.copy(), "target": self.target.name}
        return self._sensed(self._get_obs()), info

    def _set_model_errors(self) -> None:
        """The nominal masses, inertias and centres of mass, then this episode's errors of them."""
        if not self.perturbations.model_error:
            return  # the nominal model, never changed
        m, draw = self.model, self._draw
        mass, inertia, ipos = self._nominal_model
        m.body_mass[:], m.body_inertia[:], m.body_ipos[:] = mass, inertia, ipos
        for k, body in enumerate((self._body_L, self._body_R)):
            m.body_mass[body] *= draw.mass_scale[k]
            m.body_inertia[body] *= draw.inertia_scale[k]
            m.body_ipos[body] += draw.com_shift[k]
        mujoco.mj_setConst(m, self.data)  # the subtree masses that the CoM is computed from

    def _sensed(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        """The observation as the sensors report it (``obs`` itself without sensor perturbations);
        the true one stays in :attr:`true_observation`."""
        self.true_observation = obs
        return sensed(obs, self.perturbations, self._draw, self.np_random) if self._noisy else obs

    # ------------------------------------------------------------------ step
    def step(self, action: Any) -> tuple[NDArray[np.float64], float, bool, bool, dict[str, Any]]:
        if self.drop is None:
            raise RuntimeError("call reset() before step() (a reset that raised leaves no drop to step)")
        if self._landed:
            raise RuntimeError("the device has landed: call reset() before step()")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,):
            raise ValueError(f"action must have shape (2,), got shape {a.shape}: {action!r}")
        a0, a1 = float(a[0]), float(a[1])
        if not (math.isfinite(a0) and math.isfinite(a1)):
            raise ValueError(f"action must be finite, got {action!r}")
        m, d = self.model, self.data
        tau_max = self.params.tau_max
        tau0, tau1 = min(max(a0, -1.0), 1.0) * tau_max, min(max(a1, -1.0), 1.0) * tau_max
        d.ctrl[0], d.ctrl[1] = tau0, tau1
        t0 = d.time
        applied = d.act.copy()  # the lagging motors' torques at the start of the step (empty without lag)
        # No contact is possible while the CoM stays higher than the device's reach, and the CoM
        # height is exact in free fall: take those physics steps in one call, the rest one by one.
        safe = self._ground.contact_free_steps()
        if safe >= self.frame_skip:
            mujoco.mj_step(m, d, nstep=self.frame_skip)
        else:
            if safe > 0:
                mujoco.mj_step(m, d, nstep=safe)
            self._landed = self._ground.step_until_contact(self.frame_skip - safe)
        if self._landed:
            m.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        mujoco.mj_forward(m, d)
        mujoco.mj_subtreeVel(m, d)

        elapsed = d.time - t0
        K = self.energy_weight
        if len(applied):  # the torque applied, which follows the command with a lag
            per_motor = lagged_energy(applied, np.array([tau0, tau1]), self.perturbations.motor_time_constant, elapsed)
            energy, reward_energy = float(per_motor.sum()), -float(K @ per_motor)
        else:
            energy = (tau0 * tau0 + tau1 * tau1) * elapsed
            reward_energy = -(K[0] * tau0 * tau0 + K[1] * tau1 * tau1) * elapsed
        self._energy_total += energy
        obs = self._get_obs()
        if not math.isfinite(obs.sum()):
            raise RuntimeError(
                f"the simulation diverged (non-finite state) at t = {d.time:.4f} s: qpos={d.qpos}, qvel={d.qvel}"
            )
        info: dict[str, Any] = {
            "reward_energy": reward_energy,
            "reward_posture": 0.0,
            "torque_energy": energy,
            "torque_energy_total": self._energy_total,
            "time": d.time,
            "is_success": False,
        }
        reward = reward_energy
        if self._landed:
            info.update(self._landing_info(obs))
            reward += info["reward_posture"]
        truncated = not self._landed and d.time >= self.max_flight_time - 1e-9
        if self.render_mode == "human":
            self.render()
        return self._sensed(obs), reward, self._landed, truncated, info

    # ------------------------------------------------------------------ observation and landing
    def _get_obs(self) -> NDArray[np.float64]:
        d, obs = self.data, self._obs
        R_L, R_R = d.xmat[self._body_L], d.xmat[self._body_R]
        obs[Obs.R_L] = np.clip(R_L, -1.0, 1.0)  # round-off can put an entry of ±1 an ulp outside the Box
        obs[Obs.omega_L] = d.qvel[3:6]  # the free joint's angular velocity is in the body frame
        obs[Obs.omega_R] = R_R.reshape(3, 3).T @ d.cvel[self._body_R, 0:3]  # cvel's rotation part is in the world frame
        obs[Obs.theta_R] = d.qpos[7:9]
        obs[Obs.theta_R_dot] = d.qvel[6:8]
        com_z = d.subtree_com[self._body_L, 2]
        vz = d.subtree_linvel[self._body_L, 2]
        g = self.params.gravity
        h_low = max(self._ground.lowest_height(), 0.0)
        obs[Obs.com_height], obs[Obs.com_speed] = com_z, vz
        obs[Obs.time_to_landing] = (vz + math.sqrt(vz * vz + 2.0 * g * h_low)) / g
        return obs.copy()

    def _landing_info(self, obs: NDArray[np.float64]) -> dict[str, Any]:
        omega_L, omega_R, theta_R_dot = obs[Obs.omega_L], obs[Obs.omega_R], obs[Obs.theta_R_dot]
        error = self.target.orientation_error(obs[Obs.R_L].reshape(3, 3))
        hinge_error = self.target.hinge_error(obs[Obs.theta_R])  # 0: the targets of v0 leave the hinges free
        body, faces, feature = self._ground.contact_features()
        on_face = first_contact_on_face(self.target, body, faces)
        rates = np.r_[omega_L, omega_R, theta_R_dot]
        max_rate = max(float(np.linalg.norm(omega_L)), float(np.linalg.norm(omega_R)), float(np.abs(theta_R_dot).max()))
        error_deg = math.degrees(error)
        assert self.drop is not None
        return {
            "reward_posture": -self.orientation_weight * (error + hinge_error)
            - self.velocity_weight * float(np.linalg.norm(rates)),
            "is_success": landing_success(error_deg, max_rate, on_face, self.drop.at_rest, math.degrees(hinge_error)),
            "orientation_error_deg": error_deg,
            "hinge_error_deg": math.degrees(hinge_error),
            "omega_L": float(np.linalg.norm(omega_L)),
            "omega_R": float(np.linalg.norm(omega_R)),
            "theta_R_dot": theta_R_dot.copy(),
            "max_rate": max_rate,
            "landing_time": float(self.data.time),
            "contact_body": body,
            "contact_faces": faces,
            "contact_feature": feature,
            "first_contact_on_face": on_face,
        }

    # ------------------------------------------------------------------ state access for controllers
    def get_posture(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The current ``q`` (rad) and ``q̇`` (rad/s) in the paper's coordinates (Eq. 11)."""
        d = self.data
        R_L = posture.quat_to_matrix(d.qpos[3:7])
        theta_L = posture.matrix_to_euler123(R_L)
        theta_L_dot = posture.body_rates_to_euler_rates(theta_L, d.qvel[3:6])
        return np.r_[theta_L, d.qpos[7:9]], np.r_[theta_L_dot, d.qvel[6:8]]

    # ------------------------------------------------------------------ rendering
    def render(self) -> NDArray[np.uint8] | NDArray[np.float32] | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' to make()")
            return None
        if self.mujoco_renderer is None:
            if "MUJOCO_GL" not in os.environ and sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
                # No display: a window-system context would die in MuJoCo's OpenGL; EGL renders headless.
                os.environ["MUJOCO_GL"] = "egl"
            from gymnasium.envs.mujoco.mujoco_rendering import MujocoRenderer

            width, height, camera_name = self._renderer_args
            self.mujoco_renderer = MujocoRenderer(
                self.model, self.data, DEFAULT_CAMERA_CONFIG, width, height, camera_name=camera_name
            )
        return self.mujoco_renderer.render(self.render_mode)

    def close(self) -> None:
        if self.mujoco_renderer is not None:
            self.mujoco_renderer.close()
            self.mujoco_renderer = None
