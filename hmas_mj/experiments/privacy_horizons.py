"""Privacy against the horizon and the links tapped (docs/privacy.md, issue 36 item 3).

    python -m hmas_mj.experiments.privacy_horizons --out runs/privacy_horizons [--keys 20]

runs ``scenarios/privacy_agent4.toml`` for the longest horizon with every agent tapped, per scheme and
key (``privacy.key`` = ``run.seed`` = 0..keys-1; a scheme is ``name`` or ``name:preset``, the preset
``keyed`` unless named, so ``ipp:paper`` is the paper's calibration, whose masks do not depend on the key
and whose runs differ only by ``run.seed``), and scores the causal attackers over [25 s, H] for
each horizon H of :data:`HORIZONS` (the attackers are causal, so the first H seconds of the long run are
the H-second run). Links: *one link* is the best of the one-link attackers (naive, gap, shape_fit),
*in-neighbours* the inversion attacker (the target's link and every link into it), *all links* the best
of every attacker. Writes ``privacy_horizons.md`` and ``.json``: per scheme, horizon and link set, the
smallest gain over the tapped agents (against their weakest receivers) and the secrecy (attacker RMSE
over the prior's), mean +- std and worst over the keys.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from hmas_mj.analysis.rundir import write_study
from hmas_mj.cyber.eavesdroppers import evaluate, watched_leader
from hmas_mj.loading import load_scenario
from hmas_mj.sim.runner import Simulation

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "scenarios" / "privacy_agent4.toml"
HORIZONS = (76.0, 200.0, 400.0)
SCHEMES = ("ipp", "modal")  # the --schemes default
ONE_LINK = ("naive", "gap", "shape_fit")
LINKS = {"one link": ONE_LINK, "in-neighbours": ("inversion",), "all links": (*ONE_LINK, "inversion")}


def _spec(spec: str) -> tuple[str, str]:
    """``"ipp:paper"`` -> ("ipp", "paper"); ``"modal"`` -> ("modal", "keyed")."""
    name, _, preset = spec.partition(":")
    return name, preset or "keyed"


def _label(spec: str) -> str:
    name, preset = _spec(spec)
    return name if name == "dp" else f"{name}, {preset}"  # dp's noise has no preset


def _one(spec: str, key: int, horizons: tuple[float, ...]) -> dict[str, Any]:
    scheme, preset = _spec(spec)
    over = [
        f"run.duration={max(horizons)}", f"run.eval_window=[25.0, {max(horizons)}]", "output.rrd=false",
        'privacy.tapped=["all"]', f"privacy.scheme={scheme}", f"privacy.preset={preset}",
        "privacy.scale_spread=0.1", f"privacy.key={key}", f"run.seed={key}",
        f"privacy.attackers={list(LINKS['all links'])!r}".replace("'", '"'),
    ]  # fmt: skip
    sc = load_scenario(SCENARIO, over)
    tr = Simulation(sc).run().trajectory.arrays()
    t = tr["time"]
    watched = watched_leader(tr["positions"][:, :, :2], tr["references"] - tr["leader"][:, None, :2])
    out = {}
    for h in horizons:
        n = int(np.searchsorted(t, h - 1e-9))
        window = (t[:n] >= 25.0) & (t[:n] <= h)
        ev = evaluate(sc, tr["wire_sent"][:n], tr["wire_decoded"][:n], tr["estimates"][:n], window,
                      watched[:n])  # fmt: skip
        att = ev["attackers"]
        out[f"{h:g}"] = {
            links: {
                "gain": min(att[a]["min_privacy_gain"] for a in names),
                "secrecy": min(att[a]["min_secrecy"] for a in names),
            }
            for links, names in LINKS.items()
        }
    return out


def _job(args: tuple[str, int, tuple[float, ...]]) -> dict[str, Any]:
    return _one(*args)


def study(
    keys: int, workers: int, schemes: tuple[str, ...] = SCHEMES
) -> dict[str, list[dict[str, Any]]]:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from hmas_mj.workers import one_thread

    jobs = [(s, k, HORIZONS) for s in schemes for k in range(keys)]
    # spawned, one numba thread each (a forked child must not use the parent's numba threads)
    spawn = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=spawn, initializer=one_thread) as pool:
        res = list(pool.map(_job, jobs))
    out: dict[str, list[dict[str, Any]]] = {s: [] for s in schemes}
    for (s, _k, _h), r in zip(jobs, res, strict=True):
        out[s].append(r)
        print(f"privacy_horizons: {s} key {_k} done", flush=True)
    return out


def _ms(x: np.ndarray) -> str:
    return f"{x.mean():.3f} +- {x.std(ddof=1) if x.size > 1 else 0.0:.3f}"


def table(res: dict[str, list[dict[str, Any]]]) -> str:
    lines = [
        "| scheme | horizon [s] | links | gain, mean +- std | gain, worst key | secrecy, mean +- std "
        "| secrecy, worst key |",
        "| --- | ---: | --- | ---: | ---: | ---: | ---: |",
    ]
    for s, runs in res.items():
        for h in (f"{h:g}" for h in HORIZONS):
            for links in LINKS:
                g = np.array([r[h][links]["gain"] for r in runs])
                c = np.array([r[h][links]["secrecy"] for r in runs])
                cells = f"{_ms(g)} | {g.min():.3f} | {_ms(c)} | {c.min():.3f}"
                lines.append(f"| {_label(s)} | {h} | {links} | {cells} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="folder for the table and json")
    ap.add_argument("--keys", type=int, default=20)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--schemes", nargs="+", default=list(SCHEMES), metavar="NAME[:PRESET]",
                    help="schemes to measure, preset keyed unless named (ipp:paper)")  # fmt: skip
    args = ap.parse_args(argv)
    for spec in args.schemes:
        name, preset = _spec(spec)
        if preset not in ("paper", "keyed"):
            ap.error(f"--schemes {spec}: preset {preset!r} is not one of paper, keyed")
    res = study(args.keys, args.workers, tuple(args.schemes))
    write_study(args.out, "privacy_horizons", table(res), res)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
