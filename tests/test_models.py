"""Model lint (after MuJoCo Menagerie's model tests): every scene compiles, runs 1 s under random controls
inside ctrlrange with no MuJoCo warning, and every element has a name."""

from __future__ import annotations

import os

import mujoco
import numpy as np
import pytest

from conftest import make_scenario, paper_raw
from hmas_mj.loading import parse_scenario
from hmas_mj.sim.scene import MODELS_DIR, build_scene

OBSTACLES = [
    {
        "name": "o_air",
        "layer": "air",
        "radius": 1.0,
        "motion": {"kind": "line", "start": [-20, 0], "velocity": [1, 0]},
    },
    {
        "name": "o_ground",
        "layer": "ground",
        "radius": 0.8,
        "motion": {"kind": "circle", "center": [0, 0], "radius": 20, "omega": 0.1},
    },
    {"name": "o_both", "layer": "both", "radius": 1.5, "motion": {"kind": "static", "position": [30, 30]}},
]


def _scenes():
    yield "uav", make_scenario([{"name": "a", "kind": "uav", "initial_position": [0, 13.5]}])
    yield "ugv_diff", make_scenario([{"name": "a", "kind": "ugv", "initial_position": [0, 13.5]}])
    yield (
        "ugv_holonomic",
        make_scenario([{"name": "a", "kind": "ugv", "drive": "holonomic", "initial_position": [0, 13.5]}]),
    )
    raw = paper_raw()
    yield "paper", parse_scenario(raw, "paper")
    raw["obstacles"] = OBSTACLES
    yield "paper_with_obstacles", parse_scenario(raw, "paper+obstacles")


SCENES = dict(_scenes())


@pytest.mark.parametrize("name", list(SCENES))
def test_scene_runs_one_second_under_random_controls_without_warnings(name: str) -> None:
    scene = build_scene(SCENES[name])
    model = scene.model
    data = scene.make_data()
    rng = np.random.default_rng(0)
    lo, hi = model.actuator_ctrlrange.T
    assert np.all(model.actuator_ctrllimited), "every actuator should have a ctrlrange"
    steps = int(round(1.0 / model.opt.timestep))
    for _ in range(steps):
        data.ctrl[:] = rng.uniform(lo, hi)
        mujoco.mj_step(model, data)
    assert data.time == pytest.approx(1.0)
    warnings = {mujoco.mjtWarning(i).name: int(data.warning[i].number) for i in range(len(data.warning))}
    assert not any(warnings.values()), warnings
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))


@pytest.mark.parametrize("name", list(SCENES))
def test_every_element_is_named(name: str) -> None:
    model = build_scene(SCENES[name]).model
    kinds = {
        "body": model.nbody,
        "joint": model.njnt,
        "geom": model.ngeom,
        "site": model.nsite,
        "actuator": model.nu,
        "sensor": model.nsensor,
        "camera": model.ncam,
        "light": model.nlight,
        "material": model.nmat,
        "texture": model.ntex,
    }
    for kind, count in kinds.items():
        for i in range(count):
            assert getattr(model, kind)(i).name, f"unnamed {kind} #{i}"


def test_robot_files_compile_alone_and_the_hover_keyframe_balances_gravity() -> None:
    for path in sorted(MODELS_DIR.glob("*.xml")):
        mujoco.MjModel.from_xml_path(str(path))  # every file compiles on its own
    model = mujoco.MjModel.from_xml_path(str(MODELS_DIR / "uav.xml"))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("hover").id)
    mujoco.mj_forward(model, data)
    # Level and untorqued: the thrust has no horizontal part, so nothing moves.
    assert np.all(data.actuator_force == 0.0)
    assert np.allclose(data.qacc, 0.0, atol=1e-9)


def test_scene_has_named_cameras_and_a_1080p_offscreen_buffer() -> None:
    model = build_scene(SCENES["paper"]).model
    for cam in ("overview", "top_down"):
        assert model.camera(cam).id >= 0
    assert model.vis.global_.offwidth >= 1920 and model.vis.global_.offheight >= 1080


def test_uav_parameters_come_from_the_airframe() -> None:
    """The Skydio X2 class airframe: 1.325 kg, I about roll/pitch axes 0.0367/0.0254 kg m^2."""
    model = mujoco.MjModel.from_xml_path(str(MODELS_DIR / "uav.xml"))
    assert model.body_subtreemass[0] == pytest.approx(1.325)
    assert model.dof_M0[2] == pytest.approx(0.0254)  # pitch (about body y)
    assert model.dof_M0[3] == pytest.approx(0.0367)  # roll (about body x)


def test_input_limit_becomes_the_torque_ctrlrange() -> None:
    raw = paper_raw()
    raw["agents"][0]["input_limit"] = 7.5
    model = build_scene(parse_scenario(raw)).model
    assert list(model.actuator("uav1/pitch_torque").ctrlrange) == [-7.5, 7.5]
    assert list(model.actuator("uav3/pitch_torque").ctrlrange) == [-15.0, 15.0]


def _model_arrays(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    return {k: v for k in dir(model) if not k.startswith("_") and isinstance(v := getattr(model, k), np.ndarray)}


def test_a_scene_is_composed_once_per_distinct_inputs_and_each_scene_owns_its_model() -> None:
    from hmas_mj.sim import scene as scene_module

    scene_module._compiled.cache_clear()
    raw = paper_raw()
    raw["obstacles"] = [dict(o, motion=dict(o["motion"])) for o in OBSTACLES]
    first = build_scene(parse_scenario(raw, "paper+obstacles"))
    # another seed, other losses, another obstacle path: the same MJCF, not composed again
    raw["run"]["seed"] = 7
    raw.setdefault("comms", {})["loss_follower"] = 0.2
    raw["obstacles"][0]["motion"]["velocity"] = [2, 0]
    second = build_scene(parse_scenario(raw, "paper+obstacles"))
    assert scene_module._compiled.cache_info().misses == 1
    assert second.xml == first.xml
    # bit for bit what compiling the MJCF afresh gives, and a model of its own
    fresh = _model_arrays(mujoco.MjModel.from_xml_string(first.xml))
    for got in (first.model, second.model):
        arrays = _model_arrays(got)
        assert arrays.keys() == fresh.keys()
        for name, value in fresh.items():
            assert np.array_equal(arrays[name], value, equal_nan=True), name
    step = first.model.opt.timestep
    second.model.opt.timestep = 2 * step
    second.model.body_mass[1] += 1.0
    assert first.model.opt.timestep == step
    assert first.model.body_mass[1] == fresh["body_mass"][1]
    # what the MJCF depends on: composed again
    raw["obstacles"][0]["radius"] = 2.0
    third = build_scene(parse_scenario(raw, "paper+obstacles"))
    assert scene_module._compiled.cache_info().misses == 2
    assert third.model.geom_size[third.model.geom("o_air_shape").id, 0] == 2.0
    arena = MODELS_DIR / "arena.xml"
    stat = arena.stat()
    try:
        os.utime(arena, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000_000))
    except OSError:
        pytest.skip("the installed models/ is read-only")
    try:
        build_scene(parse_scenario(raw, "paper+obstacles"))
        assert scene_module._compiled.cache_info().misses == 3  # a model file edited on disk
    finally:
        os.utime(arena, ns=(stat.st_atime_ns, stat.st_mtime_ns))
