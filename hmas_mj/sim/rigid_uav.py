"""The rigid UAV plant (``plant.uav = "rigid"``): a free body lifted by four rotors, ``models/uav_rigid.xml``.

The paper's controller runs on it unchanged. It sees the same state as on the planar plant, read from the
rigid body: the tilt of the thrust axis z (body z in world coordinates) as two angles in world axes,

    theta^x = atan2(z_x, z_z),   theta^y = -asin(z_y),

which are exactly the planar model's pitch and roll hinge angles for the same thrust axis (the planar body
is R = R_y(theta^x) R_x(theta^y), so z = (cos theta^y sin theta^x, -sin theta^y, cos theta^y cos theta^x)),
whatever the yaw, and their rates from z' = omega x z. Its input u, the planar torque input, becomes a
wanted angular acceleration in world axes, (F^y u^y, F^x u^x, the yaw hold's), turned into a body torque
I R^T alpha (gyroscopic terms left out, as a simple attitude loop does), and mixed with the collective
thrust into four rotor thrusts through the rotor geometry read from the compiled model.

The vehicle's own loops, run before every physics step:
    altitude hold: T = m (g + k_p (z_ref - z) - k_d z') / z_z, the reference being the altitude the scene put
        it at (``formation.uav_altitude``); off (``plant.altitude_hold = false``): T = m g, so a tilted
        vehicle sinks;
    yaw hold: alpha_z = -k_p psi - k_d omega_z about the initial heading psi = 0;
    rotor saturation: thrusts stay in each rotor's ctrlrange; where the pitch and roll torques do not fit,
        they are scaled down together (the ratio, the direction of the tilt, is kept), then the yaw torque
        gets what is left;
    drag: -c v on the body's velocity (``drag`` in the model file, ``plant.drag``).
The rotors' first-order lag is MuJoCo's own actuator dynamics (``dyntype="filterexact"``).
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from hmas_mj.config.scenario import AgentConfig, PlantConfig
from hmas_mj.control.dynamics import LinearModel, uav_model
from hmas_mj.errors import ModelError
from hmas_mj.sim.platforms import PlatformGroup, shared_f, tilt_capability
from hmas_mj.sim.scene import RIGID_ROTORS

_MIN_TILT_COS = 0.5  # the thrust compensation 1 / z_z stops growing past 60 deg of tilt


class RigidUavGroup(PlatformGroup, kind="uav", drive="torque", state_dim=8):
    """Rigid quadrotors: the planar plant's state and input, on a free body with four rotors."""

    def __init__(
        self, model: mujoco.MjModel, agents: Sequence[AgentConfig], indices: Sequence[int], plant: PlantConfig
    ):
        super().__init__(model, agents, indices)
        n = len(self)
        frames = [model.body(f"{a}/").id for a in self.names]
        joints = [model.body_jntadr[b] for b in frames]
        if any(j < 0 or model.jnt_type[j] != mujoco.mjtJoint.mjJNT_FREE for j in joints):
            raise ModelError("a rigid UAV needs a free joint on its attachment frame")
        self._qadr = np.array([model.jnt_qposadr[j] for j in joints])
        dof = np.array([model.jnt_dofadr[j] for j in joints])
        self._lin = dof[:, None] + np.arange(3)  # world linear velocity of the body origin
        self._ang = dof[:, None] + np.arange(3, 6)  # angular velocity in the body frame
        body = np.array([model.body(f"{a}/body").id for a in self.names])
        if (
            np.abs(model.body_ipos[body]).max() > 1e-12
            or np.abs(model.body_iquat[body] - [1, 0, 0, 0]).max() > 1e-12
        ):
            raise ModelError("a rigid UAV's body needs its centre of mass at its origin and principal axes")
        self._body = body
        self.mass = model.body_subtreemass[frames].copy()  # [kg]
        self.g = float(-model.opt.gravity[2])
        self.inertia = model.body_inertia[body].copy()  # (n, 3) about body x, y, z [kg m^2]
        self.altitude = model.qpos0[self._qadr + 2].copy()  # [m] where the scene put each vehicle
        # theta^x (pitch, about body y), theta^y (roll, about x): F = k_m L / inertia, as on the planar plant
        kml = np.array([model.numeric(f"{a}/torque_per_input").data[0] for a in self.names])
        self.F = kml[:, None] / self.inertia[:, [1, 0]]
        self.drag = np.array([model.numeric(f"{a}/drag").data[0] for a in self.names])  # [N s/m]
        self._has_drag = bool(self.drag.any())
        self._rotors = np.array([[model.actuator(f"{a}/{r}").id for r in RIGID_ROTORS] for a in self.names])
        self.rotor_max = model.actuator_ctrlrange[self._rotors, 1]  # (n, 4) [N]
        self._thrust_max = self.rotor_max.sum(axis=1)
        self._mixer = np.linalg.inv(self._allocation(model))  # (n, 4, 4): (T, tau) -> rotor thrusts
        self.plant = plant
        # The input box the rotors deliver at hover without saturating (all four corners of it): a larger
        # scenario limit would be clipped by the rotors, not by the controller's box.
        self.input_limit = np.minimum(self.input_limit, self.rotor_capability())
        self.saturated_substeps = 0  # physics steps in which a vehicle's pitch/roll torque was scaled down
        self._alpha = np.zeros((n, 3))

    def _allocation(self, model: mujoco.MjModel) -> np.ndarray:
        """(n, 4, 4) rotor thrusts -> (collective T [N], body torque tau_x, tau_y, tau_z [N m])."""
        A = np.zeros((len(self), 4, 4))
        for i, a in enumerate(self.names):
            for j, r in enumerate(RIGID_ROTORS):
                site = model.site(f"{a}/{r}")
                if site.bodyid[0] != self._body[i]:
                    raise ModelError(f"rotor site {a}/{r} must sit on {a}/body")
                gear = model.actuator_gear[self._rotors[i, j]]
                if (
                    np.abs(gear[[0, 1, 3, 4]]).max() > 0
                    or gear[2] != 1
                    or np.abs(site.quat - [1, 0, 0, 0]).max() > 0
                ):
                    raise ModelError(
                        f"rotor {a}/{r}: thrust must act along the body z axis (gear 0 0 1 0 0 c)"
                    )
                x, y, _ = site.pos
                A[i, :, j] = (1.0, y, -x, gear[5])
        return A

    def rotor_capability(self) -> np.ndarray:
        """(n,) the largest L such that every input with |u|_inf <= L, added to the hover thrust m g, keeps
        all four rotors within their range (no yaw torque)."""
        base = self._mixer[:, :, 0] * (self.mass * self.g)[:, None]  # (n, 4)
        kml = self.F * self.inertia[:, [1, 0]]  # (n, 2) torque per unit input (pitch, roll)
        out = np.full(len(self), np.inf)
        for sx in (-1.0, 1.0):
            for sy in (-1.0, 1.0):
                # tau_x = kml_roll u^y, tau_y = kml_pitch u^x
                M = self._mixer
                per_unit = M[:, :, 1] * (sy * kml[:, 1:2]) + M[:, :, 2] * (sx * kml[:, 0:1])
                out = np.minimum(out, _largest_scale(base, per_unit, self.rotor_max, cap=np.inf))
        return out

    def linear_model(self) -> LinearModel:
        return uav_model(self.g, shared_f(self.F))

    def capability(self) -> np.ndarray:
        """At fixed altitude on the four rotors' total thrust (:func:`hmas_mj.sim.platforms.tilt_capability`)."""
        return tilt_capability(self._thrust_max, self.mass, self.g)

    def _frames(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """(n, 3, 3) body rotations and (n, 3) world angular velocities omega = R omega_body."""
        R = data.xmat[self._body].reshape(-1, 3, 3)
        omega = (R @ data.qvel[self._ang][:, :, None])[:, :, 0]
        return R, omega

    def read(self, data: mujoco.MjData) -> np.ndarray:
        R, omega = self._frames(data)
        zx, zy, zz = R[:, 0, 2], R[:, 1, 2], R[:, 2, 2]
        wx, wy, wz = omega[:, 0], omega[:, 1], omega[:, 2]
        # z' = omega x z
        zdx, zdy, zdz = wy * zz - wz * zy, wz * zx - wx * zz, wx * zy - wy * zx
        x = np.empty((len(self), 8))
        x[:, 0:2] = data.sensordata[self._pos_adr[:, :2]]
        x[:, 2:4] = data.sensordata[self._vel_adr[:, :2]]
        xz2 = zx * zx + zz * zz
        x[:, 4] = np.arctan2(zx, zz)
        x[:, 5] = -np.arcsin(np.clip(zy, -1.0, 1.0))
        x[:, 6] = (zz * zdx - zx * zdz) / xz2
        x[:, 7] = -zdy / np.sqrt(xz2)
        return x

    def altitudes(self, data: mujoco.MjData) -> np.ndarray:
        """(n,) the bodies' heights [m]."""
        return data.qpos[self._qadr + 2]

    def substep(self, data: mujoco.MjData) -> None:
        R, omega = self._frames(data)
        p = self.plant
        if p.altitude_hold:
            kp, kd = p.altitude_gains
            err = self.altitude - data.qpos[self._qadr + 2]
            vz = data.qvel[self._lin[:, 2]]
            tilt = np.maximum(R[:, 2, 2], _MIN_TILT_COS)
            thrust = self.mass * (self.g + kp * err - kd * vz) / tilt
        else:
            thrust = self.mass * self.g
        np.clip(thrust, 0.0, self._thrust_max, out=thrust)
        alpha = self._alpha  # wanted angular acceleration in world axes [rad/s^2]
        alpha[:, 0] = self.F[:, 1] * self.u[:, 1]
        alpha[:, 1] = self.F[:, 0] * self.u[:, 0]
        ky, kw = p.yaw_gains
        alpha[:, 2] = -ky * np.arctan2(R[:, 1, 0], R[:, 0, 0]) - kw * omega[:, 2]
        tau = self.inertia * (alpha[:, None, :] @ R)[:, 0]  # body torque I R^T alpha [N m]
        M = self._mixer
        base = M[:, :, 0] * thrust[:, None]
        tilt_part = M[:, :, 1] * tau[:, 0:1] + M[:, :, 2] * tau[:, 1:2]
        s = _largest_scale(base, tilt_part, self.rotor_max)
        if s.min() < 1.0:
            self.saturated_substeps += 1
        f = base + s[:, None] * tilt_part
        yaw_part = M[:, :, 3] * tau[:, 2:3]
        f += _largest_scale(f, yaw_part, self.rotor_max)[:, None] * yaw_part
        data.ctrl[self._rotors] = f
        if self._has_drag:
            data.qfrc_applied[self._lin] = -self.drag[:, None] * data.qvel[self._lin]


def _largest_scale(base: np.ndarray, part: np.ndarray, hi: np.ndarray, cap: float = 1.0) -> np.ndarray:
    """(n,) the largest s in [0, cap] with 0 <= base + s part <= hi for every rotor (base within range)."""
    # room / |part| per rotor, toward the bound the part pushes to; part = 0 leaves any s free
    room = np.where(part > 0, hi - base, base)
    mag = np.abs(part)
    s = np.full(part.shape, np.inf)
    np.divide(room, mag, out=s, where=mag > 0)
    return np.clip(s.min(axis=1), 0.0, cap)
