"""The agents' visible shapes, for drawings made without MuJoCo (the Rerun recording).

Each agent's pose is carried by one body, its *pose body*: the first body of its subtree that has a joint
(a UAV's ``body`` with its slide and tilt joints, a diff-drive UGV's attachment frame with its free joint,
a holonomic UGV's ``chassis``). The run records that body's world pose every control step
(``trajectory.npz`` ``body_positions``, ``body_quaternions``); :func:`agent_geoms` gives the geoms a viewer
draws, once, in the pose body's frame at the initial pose. Wheels turning about their axles are not
followed: a wheel is a cylinder about that axis, so the drawing is the same.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

# MuJoCo geom types a viewer draws, by name; a mesh is drawn as its bounding box.
GEOM_TYPES = {
    int(mujoco.mjtGeom.mjGEOM_BOX): "box",
    int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder",
    int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere",
    int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsule",
    int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoid",
    int(mujoco.mjtGeom.mjGEOM_MESH): "box",
}
_VISIBLE_GROUPS = 3  # MuJoCo's viewer shows geom groups 0-2 by default; collision geoms sit in group 3


def pose_bodies(model: mujoco.MjModel, names: Sequence[str]) -> np.ndarray:
    """(N,) id of each agent's pose body: the first body of the subtree ``NAME/`` with a joint."""
    out = []
    for n in names:
        root = model.body(f"{n}/").id
        moving = np.flatnonzero((model.body_rootid == root) & (model.body_jntnum > 0))
        out.append(moving[0] if moving.size else root)
    return np.array(out, dtype=int)


def agent_geoms(model: mujoco.MjModel, data: mujoco.MjData, names: Sequence[str]) -> dict[str, np.ndarray]:
    """The visible geoms of every agent, each in its agent's pose-body frame at ``data``'s pose.

    Visible: group 0-2 and not fully transparent (what MuJoCo's own viewer draws by default). Returns the
    ``trajectory.npz`` keys ``agent_geom_agent`` (G,) agent index, ``agent_geom_type`` (G,) one of
    :data:`GEOM_TYPES`' names, ``agent_geom_size`` (G, 3) MuJoCo's size [m] (a mesh: its bounding box's
    half sizes), ``agent_geom_pos`` (G, 3) [m] and ``agent_geom_quat`` (G, 4) (w, x, y, z) in the pose
    body's frame, and ``agent_geom_rgba`` (G, 4) in [0, 1].
    """
    bodies = pose_bodies(model, names)
    agent_of_root = {int(model.body_rootid[b]): i for i, b in enumerate(bodies)}
    rows: dict[str, list] = {k: [] for k in ("agent", "type", "size", "pos", "quat", "rgba")}
    for g in range(model.ngeom):
        kind = GEOM_TYPES.get(int(model.geom_type[g]))
        i = agent_of_root.get(int(model.body_rootid[model.geom_bodyid[g]]))
        if kind is None or i is None or model.geom_group[g] >= _VISIBLE_GROUPS or model.geom_rgba[g, 3] <= 0:
            continue
        R_b, p_b = data.xmat[bodies[i]].reshape(3, 3), data.xpos[bodies[i]]
        R_g, p_g, size = data.geom_xmat[g].reshape(3, 3), data.geom_xpos[g].copy(), model.geom_size[g]
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
            centre, size = model.geom_aabb[g, :3], model.geom_aabb[g, 3:]
            p_g = p_g + R_g @ centre
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, (R_b.T @ R_g).ravel())
        for key, value in (("agent", i), ("type", kind), ("size", np.array(size, float)),
                           ("pos", R_b.T @ (p_g - p_b)), ("quat", quat), ("rgba", model.geom_rgba[g])):
            rows[key].append(value)
    shapes = {"agent": (0,), "type": (0,), "size": (0, 3), "pos": (0, 3), "quat": (0, 4), "rgba": (0, 4)}
    dtypes = {"agent": int, "type": str}
    return {
        f"agent_geom_{key}": np.array(rows[key], dtype=dtypes.get(key, float)).reshape(-1, *shape[1:])
        for key, shape in shapes.items()
    }
