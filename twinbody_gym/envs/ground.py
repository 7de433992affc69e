"""The ground under the twin body: the release placed above it, when contact can happen, the touchdown
instant, what touched first.

Contact is switched off in MuJoCo during the flight; this module finds the landing from the
plates' geometry instead: the first instant the lowest vertex reaches ``z = 0`` (found to a few
µs by secant steps), and which body and which of its faces, edges or corners touched.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from numpy.typing import NDArray

from twinbody_gym import posture
from twinbody_gym.cases import Drop
from twinbody_gym.model import BODY_NAMES
from twinbody_gym.params import VERTEX_SIGNS, TwinBodyParams, half_sizes, plate_vertices
from twinbody_gym.targets import FACE_NORMALS


def _axis_sign(normal: tuple[float, float, float]) -> tuple[int, int]:
    axis = int(np.argmax(np.abs(normal)))
    return axis, int(np.sign(normal[axis]))


_AXIS_FACE = {_axis_sign(normal): name for name, normal in FACE_NORMALS.items()}
_FEATURE = {1: "face", 2: "edge", 3: "corner"}
#: Margin (m) under the device's reach within which the bulk step of a control period stops.
_REACH_MARGIN = 1e-3


class Ground:
    """Contact geometry of one MuJoCo model and data of the twin body.

    Args:
        model, data: the env's MuJoCo model and data.
        params: the parameters the model was built from.
        contact_tolerance: height band (m) above the lowest vertex that counts as touching, to name
            the landing face, edge or corner.
        extra_reach: how much farther (m) than ``params.reach`` a point of the device may be from
            its centre of mass: the room that masses and centres of mass other than the nominal
            ones (``twinbody_gym.perturbations``) can take.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        params: TwinBodyParams,
        contact_tolerance: float,
        extra_reach: float = 0.0,
    ):
        self.model, self.data, self.params = model, data, params
        self.contact_tolerance = contact_tolerance
        self.reach = params.reach + extra_reach
        self._body_L = model.body(BODY_NAMES[0]).id
        geom_ids = [model.geom(name).id for name in BODY_NAMES]
        if geom_ids[1] != geom_ids[0] + 1:
            raise RuntimeError(f"the MJCF must list the geoms L and R one after the other, got ids {geom_ids}")
        self._geoms = slice(geom_ids[0], geom_ids[0] + 2)  # a slice: numpy views, no copies, per step
        self._half_sizes = half_sizes(params)
        self._vertices_local = plate_vertices(params)

    def place(self, drop: Drop) -> None:
        """Set the MuJoCo state to ``drop``: CoM at (0, 0, h0) and at rest, rates as given."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        # Collision detection is off in flight: RK4's intermediate stages would otherwise apply
        # contact forces inside the step that crosses the ground. Landing is found geometrically
        # (the same vertex-below-plane test as MuJoCo's box-plane collision) and contacts are
        # switched back on at the landing instant, so data.contact then holds the first contacts.
        m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
        q, qd = drop.posture, drop.velocity
        d.qpos[3:7] = posture.matrix_to_quat(posture.euler123_to_matrix(q[:3]))
        d.qpos[7:9] = q[3:5]
        d.qvel[3:6] = posture.euler_rates_to_body_rates(q[:3], qd[:3])
        d.qvel[6:8] = qd[3:5]
        mujoco.mj_forward(m, d)
        mujoco.mj_subtreeVel(m, d)
        # A rigid shift of L's free joint moves the whole device: put the CoM at h0 and at rest.
        d.qpos[0:3] += np.array([0.0, 0.0, drop.height]) - d.subtree_com[self._body_L]
        d.qvel[0:3] -= d.subtree_linvel[self._body_L]
        mujoco.mj_forward(m, d)
        mujoco.mj_subtreeVel(m, d)
        lowest = self.lowest_point()[0]
        if lowest <= 0.0:
            raise ValueError(
                f"height {drop.height!r} m is too low for this posture: the device would start "
                f"{-lowest * 1000:.1f} mm below the ground"
            )

    def contact_free_steps(self) -> int:
        """How many physics steps from now the device surely stays clear of the ground."""
        d, h, g = self.data, self.model.opt.timestep, self.params.gravity
        z = d.subtree_com[self._body_L, 2] - self.reach - _REACH_MARGIN
        vz = d.subtree_linvel[self._body_L, 2]
        if z <= 0.0:
            return 0
        # Solve z + vz t - g t²/2 = 0 for the first t > 0 (free fall of the CoM).
        t = (vz + math.sqrt(vz * vz + 2.0 * g * z)) / g
        return int(t / h)

    def step_until_contact(self, nstep: int) -> bool:
        """Step up to ``nstep`` physics steps; stop at the first ground contact (True if it happened)."""
        m, d = self.model, self.data
        for _ in range(nstep):
            qpos, qvel, act, time = d.qpos.copy(), d.qvel.copy(), d.act.copy(), d.time
            before = self.lowest_height()
            mujoco.mj_step(m, d)
            mujoco.mj_kinematics(m, d)
            after = self.lowest_height()
            if after <= 0.0:
                d.qpos[:], d.qvel[:], d.act[:], d.time = qpos, qvel, act, time  # act: the lagging motors' torques
                self._integrate_to_contact(before, after)
                return True
        return False

    def _integrate_to_contact(self, before: float, after: float) -> None:
        """From a state ``before`` m above the ground, one step ahead of which the device is ``after``
        (<= 0) m below it, integrate to the touchdown instant by secant steps (a few µs of error)."""
        m, d = self.model, self.data
        h = m.opt.timestep
        remaining = h
        try:
            for _ in range(20):
                # Secant estimate of the time to touchdown, plus 0.1 µs so the step lands just past it.
                dt = min(remaining, remaining * before / (before - after) + 1e-7)
                m.opt.timestep = dt
                mujoco.mj_step(m, d)
                mujoco.mj_kinematics(m, d)
                remaining -= dt
                low = self.lowest_height()
                if low <= 0.0 or remaining <= 0.0:
                    return
                before = low
        finally:
            m.opt.timestep = h

    def vertex_heights(self) -> NDArray[np.float64]:
        """World heights (m) of the 8 vertices of each plate, shape (2, 8): row 0 L, row 1 R."""
        d, geoms = self.data, self._geoms
        # Third row of each geom's rotation matrix, dotted with the local vertices.
        return d.geom_xpos[geoms, 2:3] + d.geom_xmat[geoms, 6:9] @ self._vertices_local.T

    def lowest_height(self) -> float:
        """Height (m) of the lowest point of the device."""
        d, geoms = self.data, self._geoms
        # A box's lowest vertex is its centre minus the sum of |R[2, i]| * half_size[i].
        return float((d.geom_xpos[geoms, 2] - np.abs(d.geom_xmat[geoms, 6:9]) @ self._half_sizes).min())

    def lowest_point(self) -> tuple[float, int]:
        """Height (m) of the lowest vertex of the device and the index (0 L, 1 R) of its body."""
        heights = self.vertex_heights()
        k = int(np.argmin(heights))
        return float(heights.flat[k]), k // 8

    def contact_features(self) -> tuple[str, tuple[str, ...], str]:
        """Body, faces and kind (face/edge/corner) of the first contact with the ground."""
        heights = self.vertex_heights()
        low, body = self.lowest_point()
        heights = heights[body]
        touching = VERTEX_SIGNS[heights <= low + self.contact_tolerance]
        shared = [(axis, int(touching[0, axis])) for axis in range(3) if np.all(touching[:, axis] == touching[0, axis])]
        faces = tuple(_AXIS_FACE[s] for s in shared)
        return BODY_NAMES[body], faces, _FEATURE.get(len(faces), "face")
