"""Agent platforms: read each agent's linear state from MjData and turn inputs u_i into actuator commands.

Agents of one platform (UAV, diff-drive UGV, holonomic UGV) are handled together as a group, with index
arrays resolved once from the compiled model, so every per-step operation is a numpy array operation.
Every physical parameter (mass, inertia, gear, wheel radius, track, look-ahead distance) is read from the
compiled model, never repeated here.

State read each control step (all from MuJoCo, after ``mj_step1`` so derived quantities match qpos):
    UAV: p, v from the ``position``/``velocity`` site sensors; theta = (pitch, roll) and q from the hinges.
    UGV: p, v of the look-ahead point from its site sensors; the diff drive's inner loop also reads the
         chassis yaw, forward speed and yaw rate from its free joint.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np

from hmas_mj.config.scenario import AgentConfig, PlantConfig
from hmas_mj.control.dynamics import LinearModel, uav_model, ugv_model
from hmas_mj.control.interface import Sensing
from hmas_mj.control.platform import PlatformSpec
from hmas_mj.errors import ModelError
from hmas_mj.sim.inner_loops import (
    diff_drive_rows,
    diff_drive_torques,
    read_point_states,
    read_tilts,
    uav_thrust,
    unicycle_states,
)

SLIP_SPEED = 0.05  # [m/s] wheel rim speed beyond the ground speed at which traction control acts


class PlatformGroup:
    """Common part of the agent groups: sensor indices, input limits, the output point."""

    kind: str = ""  # "uav" or "ugv"
    drive: str = ""  # "torque", "diff" or "holonomic" (hmas_mj.control.platform.PlatformSpec)
    state_dim: int = 0  # the linear model's state size
    # Physics substeps in which the inner loop cut a wheel's torque (traction control) or scaled a vehicle's
    # torques to the motors' limits; only the diff-drive UGVs have such a loop.
    traction_substeps: int = 0
    saturated_substeps: int = 0

    def __init_subclass__(cls, kind: str = "", drive: str = "", state_dim: int = 0, **kw: Any) -> None:
        super().__init_subclass__(**kw)
        cls.kind, cls.drive, cls.state_dim = kind, drive, state_dim

    def __init__(self, model: mujoco.MjModel, agents: Sequence[AgentConfig], indices: Sequence[int]):
        self.model = model
        self.agents = tuple(agents)
        self.names = tuple(a.name for a in agents)
        self.indices = np.asarray(indices, dtype=int)  # positions of these agents in the scenario order
        # |u|_inf bound the group accepts (the scenario's, or less where the platform cannot deliver it).
        self.input_limit = np.array([a.input_limit for a in agents])
        self._pos_adr = self._sensor_adr("position")
        self._vel_adr = self._sensor_adr("velocity")
        self.u = np.zeros((len(agents), 2))

    def __len__(self) -> int:
        return len(self.agents)

    def _sensor_adr(self, sensor: str) -> np.ndarray:
        adr = [self.model.sensor_adr[self.model.sensor(f"{n}/{sensor}").id] for n in self.names]
        return np.asarray(adr)[:, None] + np.arange(3)

    def _dof(self, joint: str) -> np.ndarray:
        return np.array([self.model.jnt_dofadr[self.model.joint(f"{n}/{joint}").id] for n in self.names])

    def _qpos(self, joint: str) -> np.ndarray:
        return np.array([self.model.jnt_qposadr[self.model.joint(f"{n}/{joint}").id] for n in self.names])

    def _actuators(self, actuator: str) -> np.ndarray:
        return np.array([self.model.actuator(f"{n}/{actuator}").id for n in self.names])

    def positions(self, data: mujoco.MjData) -> np.ndarray:
        """(n, 3) world positions [m] of the output points (UAV centre, UGV look-ahead point)."""
        return data.sensordata[self._pos_adr]

    def velocities(self, data: mujoco.MjData) -> np.ndarray:
        """(n, 3) world velocities [m/s] of the output points."""
        return data.sensordata[self._vel_adr]

    def linear_model(self) -> LinearModel:
        raise NotImplementedError

    def capability(self) -> np.ndarray:
        """(n,) the horizontal acceleration [m/s^2] each vehicle's actuators can give it in any direction,
        read from the compiled model (the feasibility envelope's a; no controller setting enters it)."""
        raise NotImplementedError

    def spec(self) -> PlatformSpec:
        """The group as the control layer sees it (no MuJoCo): indices, limits, linear model, gains."""
        F = getattr(self, "F", np.zeros((len(self), 2)))
        g = float(-self.model.opt.gravity[2])
        lookahead = getattr(self, "lookahead", None)  # diff-drive UGVs only
        model = self.linear_model()
        return PlatformSpec(self.kind, self.drive, self.indices, self.input_limit, model, F, g, lookahead)

    def read(self, data: mujoco.MjData) -> np.ndarray:
        """(n, state_dim) linear-model states x_i."""
        raise NotImplementedError

    def command(self, data: mujoco.MjData, u: np.ndarray) -> np.ndarray:
        """Hold the inputs u (n, 2) for the coming control step; returns them clipped to the limits.

        Written into ``self.u`` in place: the compiled physics phase reads it there (a view of its pack)."""
        lim = self.input_limit[:, None]
        np.minimum(np.maximum(u, -lim), lim, out=self.u)  # (np.clip, cheaper)
        return self.u.copy()

    def substep(self, data: mujoco.MjData) -> None:
        """Low-level actuation before every physics step (UAV thrust, wheel inner loop)."""


def shared_f(F: np.ndarray) -> np.ndarray:
    """The one (2,) F of a UAV group's airframe (make_groups puts each airframe in a group of its own)."""
    if not np.array_equal(F, np.broadcast_to(F[0], F.shape)):
        raise ModelError("the UAVs of one group must share one airframe (one F)")
    return F[0]


class UavGroup(PlatformGroup, kind="uav", drive="torque", state_dim=8):
    """Quadrotor-like UAVs in the altitude plane: torque inputs on pitch and roll; the altitude is fixed by
    the model (no z joint), so the thrust only turns the tilt into horizontal force."""

    def __init__(self, model: mujoco.MjModel, agents: Sequence[AgentConfig], indices: Sequence[int]):
        super().__init__(model, agents, indices)
        self._slide = np.stack([self._dof("x"), self._dof("y")], axis=1)
        self._angle_q = np.stack([self._qpos("pitch"), self._qpos("roll")], axis=1)
        self._angle_v = np.stack([self._dof("pitch"), self._dof("roll")], axis=1)
        self._torque = np.stack([self._actuators("pitch_torque"), self._actuators("roll_torque")], axis=1)
        self._thrust = np.stack([self._actuators("thrust_x"), self._actuators("thrust_y")], axis=1)
        self.thrust_max = model.actuator_ctrlrange[self._thrust[:, 0], 1].copy()  # rotor total [N]
        body = [model.body(f"{n}/body").id for n in self.names]
        self._body = np.array(body)
        self.mass = model.body_subtreemass[body].copy()
        self.g = float(-model.opt.gravity[2])
        self._weight = self.mass * self.g  # [N]
        gear = model.actuator_gear[self._torque, 0]  # k_m L [N m per unit input]
        inertia = model.dof_M0[self._angle_v]  # about the pitch and roll axes [kg m^2]
        self.F = gear / inertia  # (n, 2) diagonal of F [rad/s^2 per unit]

    def linear_model(self) -> LinearModel:
        return uav_model(self.g, shared_f(self.F))

    def capability(self) -> np.ndarray:
        """Holding its altitude (T cos theta = m g) at the rotors' total thrust: sqrt(T^2 - (m g)^2) / m."""
        return tilt_capability(self.thrust_max, self.mass, self.g)

    def read(self, data: mujoco.MjData) -> np.ndarray:
        x = np.empty((len(self), 8))
        read_point_states(data.sensordata, self._pos_adr, self._vel_adr, x)
        read_tilts(data.qpos, data.qvel, self._angle_q, self._angle_v, x)
        return x

    def command(self, data: mujoco.MjData, u: np.ndarray) -> np.ndarray:
        applied = super().command(data, u)
        data.ctrl[self._torque] = applied
        return applied

    def substep(self, data: mujoco.MjData) -> None:
        """The collective thrust T = m g / (cos pitch cos roll) (at most the rotor total), applied as its
        horizontal components T z_x, T z_y on the slides, z the body axis (current after mj_step1)."""
        uav_thrust(
            data.qpos,
            data.xmat,
            data.ctrl,
            self._angle_q,
            self._body,
            self._thrust,
            self._weight,
            self.thrust_max,
        )


class HolonomicUgvGroup(PlatformGroup, kind="ugv", drive="holonomic", state_dim=4):
    """UGVs on planar slide joints: ctrl is the point acceleration (gear = mass), the exact model (30)."""

    def __init__(self, model: mujoco.MjModel, agents: Sequence[AgentConfig], indices: Sequence[int]):
        super().__init__(model, agents, indices)
        self._force = np.stack([self._actuators("force_x"), self._actuators("force_y")], axis=1)

    def linear_model(self) -> LinearModel:
        return ugv_model()

    def read(self, data: mujoco.MjData) -> np.ndarray:
        x = np.empty((len(self), 4))
        read_point_states(data.sensordata, self._pos_adr, self._vel_adr, x)
        return x

    def capability(self) -> np.ndarray:
        """The slide motors' range: ctrl is the point acceleration (gear = the mass), per axis."""
        return self.model.actuator_ctrlrange[self._force, 1].min(axis=1)

    def command(self, data: mujoco.MjData, u: np.ndarray) -> np.ndarray:
        applied = super().command(data, u)
        data.ctrl[self._force] = applied
        return applied


class DiffUgvGroup(PlatformGroup, kind="ugv", drive="diff", state_dim=4):
    """Differential-drive UGVs whose look-ahead point is feedback-linearised into the double integrator.

    With axle midpoint a, heading e = (cos psi, sin psi), normal n, forward speed v, yaw rate w and
    look-ahead distance l, the point p = a + l e has p'' = (v' - l w^2) e + (v w + l w') n. For a commanded
    p'' = u the loop asks v' = u.e + l w^2 and w' = (u.n - v w) / l, and the rigid-body equations of the
    vehicle (COM a distance d ahead of the axle, no lateral slip)
        M v' - m d w^2 = (F_r + F_l),   J w' + m d v w = b (F_r - F_l),
    with M = m + 2 I_w / r^2 and J = I_axle + 2 I_w b^2 / r^2, give the wheel forces and so the torques
    r F; a pair over the motors' ctrlrange is scaled down together. m, I_axle and m d are read from
    MuJoCo's mass matrix at rest.
    """

    def __init__(self, model: mujoco.MjModel, agents: Sequence[AgentConfig], indices: Sequence[int]):
        super().__init__(model, agents, indices)
        frames = [model.body(f"{n}/").id for n in self.names]
        joints = [model.body_jntadr[b] for b in frames]
        if any(model.jnt_type[j] != mujoco.mjtJoint.mjJNT_FREE for j in joints):
            raise ModelError("a diff-drive UGV needs a free joint on its attachment frame")
        self._qadr = np.array([model.jnt_qposadr[j] for j in joints])
        self._vadr = np.array([model.jnt_dofadr[j] for j in joints])
        self._wheels = np.stack(
            [self._actuators("right_wheel_torque"), self._actuators("left_wheel_torque")], axis=1
        )
        self.torque_limit = model.actuator_ctrlrange[self._wheels, 1].copy()
        self._chassis = np.array([model.body(f"{n}/chassis").id for n in self.names])
        self._twist = self._vadr[:, None] + np.array([0, 1, 5])
        self._local = np.arange(len(self))  # a group's own row order (drive_rows, unicycle)
        self._torque = np.zeros((len(self), 2))
        self._wheel_dofs = np.stack([self._dof("right_wheel"), self._dof("left_wheel")], axis=1)
        self.traction_substeps = 0
        # Geometry and inertia per vehicle (a heterogeneous team gives each its own; hmas_mj.sim.scene).
        names = self.names
        self.wheel_radius = np.array([model.geom_size[model.geom(f"{n}/right_tyre").id, 0] for n in names])
        self.half_track = np.array([abs(model.body_pos[model.body(f"{n}/right_wheel").id, 1]) for n in names])
        self.lookahead = np.array([model.site_pos[model.site(f"{n}/lookahead").id, 0] for n in self.names])
        data0 = mujoco.MjData(model)
        mujoco.mj_forward(model, data0)
        M = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data0, M)
        v0 = self._vadr
        wheel_dof = self._wheel_dofs[:, 0]
        self.mass = M[v0, v0].copy()
        self.md = M[v0 + 1, v0 + 5].copy()  # mass x COM offset ahead of the axle [kg m]
        i_axle = M[v0 + 5, v0 + 5]
        i_wheel = M[wheel_dof, wheel_dof]
        r, b = self.wheel_radius, self.half_track
        self.M_eff = self.mass + 2 * i_wheel / r**2
        self.J_eff = i_axle + 2 * i_wheel * b**2 / r**2
        # What the vehicle can deliver in any direction: half the straight-line acceleration of both motors
        # at their limit (the other half stays free for the yaw the look-ahead point needs), and no more
        # than half of what the tyres grip: mu times the load the driven wheels carry (the weight the
        # caster does not, by the static balance about the caster), over the vehicle's mass.
        self.motor_capability = self.torque_limit.min(axis=1) / (r * self.M_eff)
        self.traction_capability = 0.5 * self._grip(model) / self.mass
        self.accel_capability = np.minimum(self.motor_capability, self.traction_capability)
        # (l, M_eff, m d, J_eff, b, r) per vehicle, the compiled inner loop's parameters
        per_vehicle = (self.lookahead, self.M_eff, self.md, self.J_eff, self.half_track, self.wheel_radius)
        self._params = np.stack(per_vehicle, axis=1)

        # The scenario's input limit (the paper's 15) may exceed what the vehicle can do: command no more.
        self.input_limit = np.minimum(self.input_limit, self.accel_capability)
        self.saturated_substeps = 0

    def _grip(self, model: mujoco.MjModel) -> np.ndarray:
        """(n,) [N] the largest force the driven tyres can take from the floor: mu (the tyre geom's sliding
        friction, which the scene sets to the floor's) times the load on the driven wheels at rest, the
        weight m g less the caster's share m g d / x_c (COM d ahead of the axle, caster at x_c)."""
        g = float(-model.opt.gravity[2])
        out = np.empty(len(self))
        for k, n in enumerate(self.names):
            mu = float(model.geom_friction[model.geom(f"{n}/right_tyre").id, 0])
            caster = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"{n}/caster")
            x_c = float(model.body_pos[caster, 0]) if caster >= 0 else 0.0
            on_wheels = 1.0 - (self.md[k] / self.mass[k]) / x_c if x_c != 0.0 else 1.0
            out[k] = mu * self.mass[k] * g * min(max(on_wheels, 0.0), 1.0)
        return out

    def linear_model(self) -> LinearModel:
        return ugv_model()

    def capability(self) -> np.ndarray:
        """What the motors and the tyres' grip deliver in any direction (:attr:`accel_capability`)."""
        return self.accel_capability.copy()

    def read(self, data: mujoco.MjData) -> np.ndarray:
        x = np.empty((len(self), 4))
        read_point_states(data.sensordata, self._pos_adr, self._vel_adr, x)
        return x

    def substep(self, data: mujoco.MjData) -> None:
        """The inner loop (class docstring) for every vehicle, at every physics step: heading from the chassis
        rotation matrix (current after mj_step1), forward speed and yaw rate from the free joint.

        Traction control: a wheel whose rim speed runs ahead of the ground under it (slip beyond
        SLIP_SPEED, in the direction of its torque) gets its torque cut in proportion, as a motor controller
        would; otherwise a lightly loaded wheel spins up and the vehicle loses the command. Saturation
        scales both torques of a vehicle together, so the commanded ratio of forward to yaw acceleration
        (the direction of the point's acceleration) survives; clipping each wheel alone would turn the
        vehicle the wrong way. Compiled (:func:`hmas_mj.sim.inner_loops.diff_drive_torques`)."""
        traction, saturated = diff_drive_torques(
            data.xmat, data.qvel, data.ctrl, self._chassis, self._twist, self._wheel_dofs, self._wheels,
            self.u, self._params, self.torque_limit, SLIP_SPEED, self._torque,
        )  # fmt: skip
        self.traction_substeps += traction
        self.saturated_substeps += saturated

    def unicycle(self, data: mujoco.MjData) -> np.ndarray:
        """(n, 3) heading [rad], forward speed [m/s] and yaw rate [rad/s], as the inner loop reads them."""
        out = np.empty((len(self), 3))
        self.unicycle_into(data, out, self._local)
        return out

    def unicycle_into(self, data: mujoco.MjData, out: np.ndarray, rows: np.ndarray) -> None:
        """:meth:`unicycle` written in place: vehicle i's (heading, speed, yaw rate) to out[rows[i]]."""
        unicycle_states(data.xmat, data.qvel, self._chassis, self._twist, out, rows)

    def drive_rows(
        self,
        data: mujoco.MjData,
        yaw_rate_max: float = 0.0,
        yaw_gain: float = 5.0,
        reverse_speed: float = 0.0,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The wheel-torque limits and a yaw-rate limit as rows on the commanded point acceleration u:
        (n, 6, 2) and (n, 6).

        Rows 0-3 are the motors' torque limits. The torques of :meth:`substep` are affine in u there:
        tau_R,L = k (M e +- J / (l b) n)^T u + k (M l w^2 - m d w^2 +- (m d - J / l) v w / b), k = r / 2,
        so |tau| <= tau_max is four linear rows; with them the QP asks only for what the motors can
        deliver now (the 2.7 m/s^2 box is the worst case over headings; the w^2 and v w terms take part of
        it while the vehicle turns). Rows 4-5 keep |w| <= ``yaw_rate_max``
        [rad/s] by w' <= yaw_gain (w_max - w) and its mirror, with w' = (n.u - v w) / l: a vehicle spinning
        at 2.6 rad/s to swing its look-ahead point lost tyre contact and grip in swarm_64. In reverse
        (v < 0) the limit is yaw_rate_max / (1 + |v| / ``reverse_speed``) [m/s] when that is positive: the
        heading of a reversing vehicle driven by its look-ahead point is unstable (rate |v| / l), and every
        rad/s of yaw turns its rear axis away from where the point goes (docs/physical_layer.md,
        "Oblique slow obstacles"). Zero ``yaw_rate_max``: rows 4-5 neutral. Compiled
        (:func:`hmas_mj.sim.inner_loops.diff_drive_rows`).
        """
        n = len(self)
        A = np.zeros((n, 6, 2))
        b = np.ones((n, 6))
        self.drive_rows_into(data, A, b, self._local, yaw_rate_max, yaw_gain, reverse_speed)
        return A, b

    def drive_rows_into(
        self, data: mujoco.MjData, A: np.ndarray, b: np.ndarray, rows: np.ndarray, yaw_rate_max: float = 0.0,
        yaw_gain: float = 5.0, reverse_speed: float = 0.0,
    ) -> None:  # fmt: skip
        """:meth:`drive_rows` written in place: vehicle i's rows to A[rows[i]], b[rows[i]] (rows left as
        they were where ``yaw_rate_max`` is 0: the caller's neutral rows)."""
        diff_drive_rows(
            data.xmat, data.qvel, self._chassis, self._twist, self._params, self.torque_limit,
            float(yaw_rate_max), float(yaw_gain), float(reverse_speed), A, b, rows,
        )  # fmt: skip

def tilt_capability(thrust_max: np.ndarray, mass: np.ndarray, g: float) -> np.ndarray:
    """(n,) [m/s^2] the horizontal acceleration g tan(theta_max) of a thrust-vectoring vehicle at fixed
    altitude, theta_max where the total thrust ``thrust_max`` [N] just holds the weight: T cos theta = m g,
    so a = sqrt(T^2 - (m g)^2) / m (zero if it cannot hover)."""
    w = mass * g
    return np.sqrt(np.maximum(thrust_max**2 - w**2, 0.0)) / mass


def make_groups(
    model: mujoco.MjModel, agents: Sequence[AgentConfig], plant: PlantConfig | None = None
) -> list[PlatformGroup]:
    """One group per platform present in the scene, in a fixed order (UAV, rigid UAV, diff UGV, holonomic
    UGV). Which UAV plant an agent is comes from the compiled model (a ``pitch`` hinge: planar); ``plant``
    gives the rigid UAVs' hold-loop settings (None: the defaults)."""
    from hmas_mj.sim.rigid_uav import RigidUavGroup  # it builds on PlatformGroup, defined here

    def planar(a: AgentConfig) -> bool:
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{a.name}/pitch") >= 0

    rigid = plant if plant is not None and plant.uav == "rigid" else PlantConfig(uav="rigid")
    groups: list[PlatformGroup] = []
    for make, pick in (
        (UavGroup, lambda a: a.kind == "uav" and planar(a)),
        (lambda m, ag, ix: RigidUavGroup(m, ag, ix, rigid), lambda a: a.kind == "uav" and not planar(a)),
        (DiffUgvGroup, lambda a: a.kind == "ugv" and a.drive == "diff"),
        (HolonomicUgvGroup, lambda a: a.kind == "ugv" and a.drive == "holonomic"),
    ):
        idx = [i for i, a in enumerate(agents) if pick(a)]
        if not idx:
            continue
        group = make(model, [agents[i] for i in idx], idx)
        if group.kind == "uav":  # one group per airframe: the design (22) depends on F
            _, which = np.unique(group.F, axis=0, return_inverse=True)
            which = np.ravel(which)
            if which.max() > 0:
                for j in np.unique(which):  # airframes in order of their F
                    sub = [idx[m] for m in np.flatnonzero(which == j)]
                    groups.append(make(model, [agents[i] for i in sub], sub))
                continue
        groups.append(group)
    return groups


def sense(
    groups: Sequence[PlatformGroup],
    data: mujoco.MjData,
    obstacles: np.ndarray,
    yaw_rate_max: float | None,
    reverse_speed: float = 0.0,
    unicycle: bool = False,
) -> tuple[Sensing, np.ndarray]:
    """This step's measurements of every agent, in scenario order, and the (N, 3) output-point positions.

    Args:
        obstacles: (K, 5, 2) the obstacles' scripted position and first four derivatives.
        yaw_rate_max: with a value, the diff-drive UGVs' six drive rows are included
            (:meth:`DiffUgvGroup.drive_rows`, yaw rate limit [rad/s]); ``None``: no drive rows.
        reverse_speed: [m/s] the speed in reverse at which the yaw-rate limit has halved (0: no change).
        unicycle: include the diff-drive UGVs' heading, speed and yaw rate (the backup gate reads them).
    """
    states = [g.read(data) for g in groups]
    n = sum(len(g) for g in groups)
    positions = np.empty((n, 3))
    velocities = np.empty((n, 2))
    theta, q = np.zeros((n, 2)), np.zeros((n, 2))
    for g, x in zip(groups, states, strict=True):
        positions[g.indices] = g.positions(data)
        velocities[g.indices] = x[:, 2:4]
        if g.kind == "uav":
            theta[g.indices], q[g.indices] = x[:, 4:6], x[:, 6:8]
    drive_rows, uni = None, None
    for g in groups:
        if unicycle and isinstance(g, DiffUgvGroup):
            if uni is None:
                uni = np.zeros((n, 3))
            g.unicycle_into(data, uni, g.indices)
    if yaw_rate_max is not None:
        wa, wb = np.zeros((n, 6, 2)), np.ones((n, 6))
        for g in groups:
            if isinstance(g, DiffUgvGroup):
                g.drive_rows_into(data, wa, wb, g.indices, yaw_rate_max, reverse_speed=reverse_speed)
        drive_rows = (wa, wb)
    sensing = Sensing(
        states, positions[:, :2], velocities, theta, q, obstacles, drive_rows, unicycle=uni
    )
    return sensing, positions
