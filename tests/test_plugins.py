"""The public API, run-loop hooks and plug-in controllers (examples/ run as a user would run them)."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

import hmas_mj
from conftest import PAPER, ROOT
from hmas_mj.errors import ScenarioError

SHORT = ["run.duration=2", "run.eval_window=[0.5,2.0]", "output.rrd=false"]
PLUGIN = "controller.kind=examples.centralised_barrier:CentralisedBarrier"
CROSSING = ROOT / "scenarios" / "obstacle_low_speed_crossing.toml"


def test_hooks_run_around_their_phase_in_order_and_unknown_names_are_refused() -> None:
    sim = hmas_mj.Simulation(hmas_mj.load_scenario(PAPER, SHORT))
    seen: list[tuple[str, int]] = []
    sim.add_hook("before_control", lambda s, snap: seen.append(("before", snap.k)))
    sim.add_hook("after_control", lambda s, snap: seen.append(("after", snap.k)))
    sim.add_hook("after_control", lambda s, snap: seen.append(("second", snap.k)))
    for _ in range(3):
        sim.step()
    assert seen == [(w, k) for k in range(3) for w in ("before", "after", "second")]
    with pytest.raises(ValueError, match="unknown hook 'after_controll'; hooks are before_read_state, "):
        sim.add_hook("after_controll", print)


def test_a_read_only_hook_leaves_the_run_bit_identical() -> None:
    plain = hmas_mj.Simulation(hmas_mj.load_scenario(PAPER, SHORT)).run().trajectory.arrays()
    sim = hmas_mj.Simulation(hmas_mj.load_scenario(PAPER, SHORT))
    inputs: list[np.ndarray] = []
    sim.add_hook("after_control", lambda s, snap: inputs.append(snap.u_qp.copy()))
    hooked = sim.run().trajectory.arrays()
    for key in ("positions", "inputs", "u_qp", "estimates"):
        assert np.array_equal(plain[key], hooked[key]), key
    assert np.array_equal(np.array(inputs), hooked["u_qp"])  # the hook saw what was recorded


@pytest.mark.slow
def test_the_hook_example_logs_what_the_trajectory_confirms() -> None:
    out = subprocess.run(
        [sys.executable, "examples/log_separation.py"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout
    logged = float(out.split("closest UGV pair: ")[1].split(" m")[0])
    sc = hmas_mj.load_scenario(PAPER, ["run.duration=20"])
    p = hmas_mj.Simulation(sc).run().trajectory.arrays()["positions"][:, 1::2, :2]  # ugv2, ugv4, ugv6
    gaps = [np.linalg.norm(p[:, i] - p[:, j], axis=1) for i in range(3) for j in range(i + 1, 3)]
    assert logged == pytest.approx(float(np.min(gaps)), abs=5e-4)  # printed with 3 decimals


@pytest.mark.slow
def test_the_plugin_controller_keeps_the_ugvs_clear_where_the_plain_tracker_collides(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The crossing obstacle passes through the ground layer: the centralised barrier keeps both UGVs it
    meets outside their required distance; the tracker alone drives them 3 m inside (the UAVs, which the
    example leaves to the tracker, are not judged)."""
    monkeypatch.chdir(ROOT)  # plug-ins are searched under the current directory too
    over = ["run.duration=70", "run.eval_window=[17.5,70.0]", "output.rrd=false"]
    margins = {}
    for kind in (PLUGIN, "controller.kind=nominal"):
        sc = hmas_mj.load_scenario(CROSSING, [*over, kind])
        result = hmas_mj.Simulation(sc).run()
        tr = result.trajectory.arrays()
        ugv = [i for i, a in enumerate(sc.agents) if a.kind == "ugv"]
        d = np.linalg.norm(tr["positions"][:, ugv, :2] - tr["obstacle_positions"][:, None, 0, :2], axis=2)
        margins[kind] = (d - result.scene.obstacle_safe_distances[ugv, 0]).min()
    assert margins[PLUGIN] > -0.01  # the discrete-time tolerance of the shipped controller's tests
    assert margins["controller.kind=nominal"] < -1.0


def test_the_plugin_runs_through_the_command_line_and_bad_paths_name_the_key(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from hmas_mj.cli.main import main

    monkeypatch.chdir(ROOT)
    assert main(["validate", str(PAPER), "--set", PLUGIN]) == 0  # builds it and takes the first step
    for kind, message in [
        ("nosuchpackage.ctrl:Mine", "controller.kind: cannot import 'nosuchpackage.ctrl'"),
        ("hmas_mj.control.qp:Nope", "controller.kind: module 'hmas_mj.control.qp' has no 'Nope'"),
        ("hmas_mj.control.qp:QP_SOLVED", "controller.kind: 'hmas_mj.control.qp:QP_SOLVED' is not a class"),
    ]:
        assert main(["validate", str(PAPER), "--set", f"controller.kind={kind}"]) == 2
        assert message in capsys.readouterr().err
    with pytest.raises(ScenarioError, match=r"controller\.kind: expected one of 'qp', 'nominal' or an"):
        hmas_mj.load_scenario(PAPER, ["controller.kind=not a path"])


ATTACKER = "examples.aligned_mean:AlignedMean"


def test_the_plugin_eavesdropper_passes_a_model_consistent_stream_unchanged(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from hmas_mj.cyber.eavesdroppers import make_attacker, public_knowledge

    monkeypatch.chdir(ROOT)
    sc = hmas_mj.load_scenario(PAPER.parent / "privacy_agent4.toml")
    public = public_knowledge(sc)
    a = make_attacker(ATTACKER, public, {"window": 2.0})
    phi = a.phi
    x = [np.array([0.0, 10.0, 0.7, 0.0])]
    for _ in range(999):
        x.append(phi @ x[-1])
    x = np.array(x)
    assert np.allclose(a.estimate(x), x, atol=1e-9)  # the leader's own motion is not averaged away
    pulse = np.zeros_like(x)
    pulse[500:700, :2] = np.sin(np.linspace(0, 2 * np.pi, 200, endpoint=False))[:, None]  # zero sum, [m]
    err = np.abs(a.estimate(x + pulse) - x).max(axis=1)
    assert err[500:690].max() > 0.1  # while the 2 s window holds part of the pulse, it shows
    assert err[699] < 0.05  # the window holds it whole: averaged away (up to Phi's turn over 2 s)
    assert err[899:].max() < 1e-9  # and once it has left the window, nothing of it remains


def test_the_plugin_eavesdropper_runs_through_scenario_keys_beside_the_built_in_ones(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from hmas_mj.cli.main import main

    monkeypatch.chdir(ROOT)
    table1 = PAPER.parent / "privacy_agent4.toml"
    over = ["run.duration=20", "run.eval_window=[5.0,20.0]", "output.rrd=false"]
    both = hmas_mj.load_scenario(table1, [*over, f'privacy.attackers=["naive", "{ATTACKER}"]'])
    m = hmas_mj.compute_metrics(hmas_mj.Simulation(both).run())["privacy"]["eavesdroppers"]["attackers"]
    alone = hmas_mj.load_scenario(table1, [*over, 'privacy.attackers=["naive"]'])
    naive = hmas_mj.compute_metrics(hmas_mj.Simulation(alone).run())["privacy"]["eavesdroppers"]["attackers"]
    assert m["naive"] == naive["naive"]  # the plug-in changes nothing else
    rmse = m[ATTACKER]["attacker_rmse"]["ugv4"]
    assert np.isfinite(rmse) and rmse != m["naive"]["attacker_rmse"]["ugv4"]
    bad = 'privacy.attackers=["naive", "examples.aligned_mean:Nope"]'
    assert main(["validate", str(table1), "--set", bad]) == 2  # refused before the run, not after it
    assert "privacy.attackers: module 'examples.aligned_mean' has no 'Nope'" in capsys.readouterr().err


SCHEME = "examples.keyed_offset:KeyedOffset"


def test_the_plugin_mask_scheme_masks_the_wire_and_decodes_exactly() -> None:
    """Oracle: a mask every receiver subtracts exactly leaves the observer as without masks (to rounding),
    while what crosses the wire is off by the keyed offset (mu's norm per pair)."""
    short = ["run.duration=2", "run.eval_window=[0.0,2.0]", "output.rrd=false", "privacy.eavesdrop=ugv4"]
    plain = hmas_mj.Simulation(hmas_mj.load_scenario(PAPER, [*short, "privacy.scheme=none"])).run()
    sim = hmas_mj.Simulation(hmas_mj.load_scenario(PAPER, [*short, f"privacy.scheme={SCHEME}"]))
    masked = sim.run()
    a, b = plain.trajectory.arrays(), masked.trajectory.arrays()
    np.testing.assert_allclose(b["estimates"], a["estimates"], atol=1e-9)
    gap = b["eavesdrop_message"] - b["eavesdrop_private"]
    d = sim.channel.masker.offset[0]
    np.testing.assert_allclose(gap, np.broadcast_to(d, gap.shape), atol=1e-9)
    mu = sim.channel.mu
    assert np.hypot(d[0], d[1]) == pytest.approx(np.hypot(mu[0], mu[1]))
    assert np.hypot(d[2], d[3]) == pytest.approx(np.hypot(mu[2], mu[3]))


def test_a_plugin_scheme_without_the_protocol_is_refused_naming_the_key() -> None:
    bad = "hmas_mj.cyber.comms:Eavesdropper"  # a class, but not a mask scheme
    with pytest.raises(ScenarioError, match=f"privacy.scheme: {bad} has no masks"):
        hmas_mj.Simulation(hmas_mj.load_scenario(PAPER, [f"privacy.scheme={bad}"]))


@pytest.mark.parametrize(
    "env, platform, want",
    [
        ({}, "linux", "egl"),  # headless Linux: EGL
        ({"DISPLAY": ":0"}, "linux", None),  # a display: MuJoCo's own default
        ({"WAYLAND_DISPLAY": "wayland-0"}, "linux", None),
        ({}, "darwin", None),  # macOS: its only backend
        ({"MUJOCO_GL": "osmesa"}, "linux", "osmesa"),  # the user's choice is kept
    ],
)
def test_import_chooses_egl_only_on_headless_linux(env: dict, platform: str, want: str | None) -> None:
    """``import hmas_mj`` leaves os.environ as it found it with a display or off Linux."""
    base = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY")}
    code = (f"import os, sys; sys.platform = {platform!r}; import hmas_mj; "
            "print(os.environ.get('MUJOCO_GL', 'unset'))")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], env={**base, **env}, capture_output=True, text=True,
                         check=True, cwd=ROOT)  # fmt: skip
    assert out.stdout.strip() == (want or "unset")


def test_load_plugin_imports_from_the_working_directory_and_leaves_sys_path_alone(
    tmp_path, monkeypatch
) -> None:
    """A plug-in module beside the scenarios is found as ``python -m`` would find it, and sys.path is as it
    was afterwards (it used to keep the working directory for good)."""
    from hmas_mj.config.plugins import load_plugin

    (tmp_path / "my_cwd_plugin.py").write_text("class Thing:\n    pass\n")
    monkeypatch.chdir(tmp_path)
    before = list(sys.path)
    obj = load_plugin("my_cwd_plugin:Thing", "controller.kind", "s.toml")
    assert obj.__name__ == "Thing" and obj.__module__ == "my_cwd_plugin"
    assert sys.path == before
    with pytest.raises(ScenarioError, match="controller.kind: module 'my_cwd_plugin' has no 'Other'"):
        load_plugin("my_cwd_plugin:Other", "controller.kind", "s.toml")
    assert sys.path == before


# ---- plug-in parameters: each example takes one of its own from its scenario (issue 37 item 5) --------


def test_each_example_plugin_takes_a_parameter_from_its_scenario(monkeypatch: pytest.MonkeyPatch) -> None:
    """The parameter reaches the plug-in (its effect measured against the default), through the same
    loader the command line uses."""
    monkeypatch.chdir(ROOT)
    # the controller: its barrier gains follow [controller.params] pole (k0 = p^2, k1 = 2 p for (p, p))
    base = hmas_mj.load_scenario(CROSSING, [*SHORT, PLUGIN])
    tuned = hmas_mj.load_scenario(CROSSING, [*SHORT, PLUGIN, "controller.params.pole=0.5"])
    ctrl = hmas_mj.Simulation(tuned).controller
    assert (ctrl.k0, ctrl.k1) == pytest.approx((0.25, 1.0))
    assert hmas_mj.Simulation(base).controller.k0 != pytest.approx(0.25)
    # the mask scheme: its offset is scale times mu's norm per pair
    scheme = ["privacy.scheme=examples.keyed_offset:KeyedOffset"]
    one = hmas_mj.Simulation(hmas_mj.load_scenario(PAPER, [*SHORT, *scheme])).channel.masker.offset
    two = hmas_mj.Simulation(
        hmas_mj.load_scenario(PAPER, [*SHORT, *scheme, "privacy.scheme_params.scale=2.0"])
    ).channel.masker.offset
    assert np.allclose(two, 2 * one) and np.abs(one).max() > 0
    # the attacker: its window from [privacy.attacker_params.AlignedMean]
    from hmas_mj.cyber.eavesdroppers import make_attacker, public_knowledge

    sc = hmas_mj.load_scenario(PAPER, [*SHORT, 'privacy.attackers=["examples.aligned_mean:AlignedMean"]',
                                       "privacy.attacker_params.AlignedMean.window=2.5"])  # fmt: skip
    params = sc.privacy.attacker_params["AlignedMean"]
    a = make_attacker("examples.aligned_mean:AlignedMean", public_knowledge(sc), params)
    assert a.window == 2.5 and a.n == round(2.5 / sc.run.control_dt)


@pytest.mark.parametrize(
    ("sets", "message"),
    [
        (["controller.params.pole=-1"], r"controller\.params\.pole: expected a positive number, got -1"),
        (["controller.params.poles=2"], r"controller\.params\.poles: unknown key; allowed keys are pole"),
        (["controller.kind=qp", "controller.params.pole=2"],
         r"controller\.params: the built-in 'qp' takes no parameters"),
        (["privacy.scheme=examples.keyed_offset:KeyedOffset", "privacy.scheme_params.scale=true"],
         r"privacy\.scheme_params\.scale: expected a number, got True"),
        (["privacy.attacker_params.Nobody.window=1.0"],
         r"privacy\.attacker_params\.Nobody: no plug-in attacker 'Nobody'"),
        (["controller.kind=examples.keyed_offset:KeyedOffset", "controller.params.x=1"],
         r"controller\.params\.x: unknown key; allowed keys are scale"),
    ],
)  # fmt: skip
def test_bad_plugin_parameters_are_refused_naming_the_key(
    monkeypatch: pytest.MonkeyPatch, sets: list[str], message: str
) -> None:
    monkeypatch.chdir(ROOT)
    with pytest.raises(ScenarioError, match=message):
        sc = hmas_mj.load_scenario(CROSSING, [*SHORT, PLUGIN, *sets])
        hmas_mj.Simulation(sc)


def test_a_plugin_without_params_refuses_a_table() -> None:
    from hmas_mj.config.plugins import plugin_params

    class Plain:
        pass

    assert plugin_params(Plain, {}, "controller.params", "x.toml") is None
    with pytest.raises(ScenarioError, match=r"x\.toml: controller\.params: Plain takes no parameters"):
        plugin_params(Plain, {"a": 1}, "controller.params", "x.toml")


def test_every_public_name_resolves_and_the_protocols_are_exported() -> None:
    for name in hmas_mj.__all__:
        assert getattr(hmas_mj, name) is not None, name
    from hmas_mj.cyber.eavesdroppers import Attacker
    from hmas_mj.cyber.masks import MaskScheme

    assert hmas_mj.MaskScheme is MaskScheme and hmas_mj.Attacker is Attacker
