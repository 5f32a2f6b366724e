"""Where the shipped models go wrong online: their actions beside the Oracle's, step by step.

The models of the three action sets that the shipped pipeline selects on the default
recording (every setting from the logs alone; the spin set is what ``diva train`` ships)
follow the Braitenberg leader in the lab on the development seeds (10000 on, at most 300
steps). At each step with the leader in sight, the Oracle of the same action set says what
it would do from the ground truth (it is not stepped); the step is binned by the leader's
distance: "near" (under the Oracle's 0.45 m stop distance), "mid" (to 1 m), "far" (1 m on).
Ground truth serves this diagnosis only; nothing here changes a model.

The report gives, per action set: the confusion of the Oracle's actions (rows) against the
model's (columns) in each band; the disagreements that occur most often; for the Oracle's
turns, the share the model answered by not turning (AHEAD or STOP), left and right apart,
and per band the share it answered with the other turn; per band the median difference
between the model's two best candidate values (how clearly the value tells them apart); and
the band and distance (m, camera to centre) of the leader's last sighting in each episode
that lost it.

A **decision map** tests the same models on still views: in the first frame of each of 20
episodes (the follower's start pose, with a free runway ahead), the leader is put straight
ahead at 0.3 to 2.2 m from the camera and the follower turned in place by -0.2 to 0.2 rad
(positive: the leader appears to the right); each model decides on the frame as after a
reset, and the Oracle decides from the ground truth of the same pose. The figure
(``results/failure_modes.png``) shows each cell's most frequent decision and the share
that agree with the Oracle.

    python benchmarks/failure_modes.py [--episodes 100]
    python benchmarks/failure_modes.py --quick    # a smoke run (CI)
"""

from __future__ import annotations

import math
import sys
import tempfile
from pathlib import Path

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _data import default_recording, diagnosis_plan  # noqa: E402
from _provenance import Provenance, write_report  # noqa: E402

import diva_gym  # noqa: E402, F401  (registers DiVAFollow-v0)
from arena.actions import Action  # noqa: E402
from arena.sim import Arena  # noqa: E402
from diva.experiments.figures import save  # noqa: E402
from diva.experiments.policies import ORACLE_STOP_DISTANCE, OraclePolicy  # noqa: E402
from diva.experiments.protocol import EVAL_SEED, FOLLOW_ENV  # noqa: E402
from diva.experiments.shipped import select_models  # noqa: E402
from diva.method.controller import DivaController  # noqa: E402

FAR_M = 1.0  # metres: the leader seen this far or farther is "far"
BANDS = ("near", "mid", "far")
TOP = 5  # the most frequent disagreements reported per action set
MAP_DISTANCES_M = (0.3, 0.6, 0.7, 0.8, 1.2, 1.6, 2.2)  # the leader ahead of the camera (0.7: the start)
MAP_OFFSETS_RAD = (-0.2, -0.1, 0.0, 0.1, 0.2)  # the follower turned in place (+: leader right)
MAP_POSES = 20


def band_of(distance_m: float) -> str:
    """The distance band of a leader ``distance_m`` metres from the camera."""
    if distance_m < ORACLE_STOP_DISTANCE:
        return "near"
    return "mid" if distance_m < FAR_M else "far"


def episode_steps(model, episodes: int, max_steps: int, seed: int = EVAL_SEED) -> tuple[list, list, list]:
    """Run ``model``'s controller for ``episodes`` episodes (seeds ``seed`` on). Returns the
    steps with the leader in sight, as (band, the Oracle's action, the model's action, the
    model's two best candidate values' difference); per episode (follow steps, lost, the
    band of the leader's last sighting or None, its distance there in m or None); and the
    leader's distance (m) at each step in sight."""
    controller = DivaController(model)
    actions = controller.settings.actions
    oracle = OraclePolicy(actions)
    env = gym.make(FOLLOW_ENV, actions=actions, max_episode_steps=max_steps)
    seen, ends, distances = [], [], []
    for episode in range(episodes):
        obs, info = env.reset(seed=seed + episode)
        controller.reset()
        last_band, last_distance = None, None
        while True:
            action = controller.act(obs[:, :, 0])
            if info["visible"]:
                last_band, last_distance = band_of(info["leader_distance"]), float(info["leader_distance"])
                distances.append(last_distance)
                best, second = np.sort(controller.last_values)[::-1][:2]
                seen.append((last_band, int(oracle.act(obs, info)), int(action), float(best - second)))
            obs, _, terminated, truncated, info = env.step(int(action))
            if terminated or truncated:
                break
        lost = bool(terminated)
        ends.append(
            (int(info["follow_steps"]), lost, last_band if lost else None, last_distance if lost else None)
        )
    env.close()
    return seen, ends, distances


def decision_map(models: dict, poses: int, seed: int = EVAL_SEED) -> dict:
    """Each model's decisions on still views (see the module docstring): per action set,
    ``cells[d][o]`` for distance MAP_DISTANCES_M[d] and offset MAP_OFFSETS_RAD[o] holds
    the model's and the Oracle's action counts over the poses and the share that agree."""
    arena = Arena(leader="braitenberg")
    controllers = {name: DivaController(model) for name, model in models.items()}
    oracles = {name: OraclePolicy(c.settings.actions) for name, c in controllers.items()}
    cells = {name: [[[] for _ in MAP_OFFSETS_RAD] for _ in MAP_DISTANCES_M] for name in models}
    camera_ahead = arena.config.robot.size / 2  # the camera sits on the follower's front edge
    for pose in range(poses):
        arena.reset(seed=seed + pose)
        x, y, heading = arena.world.follower.pose.tolist()
        ahead = np.array([math.cos(heading), math.sin(heading)])
        for d, distance in enumerate(MAP_DISTANCES_M):
            leader_xy = np.array([x, y]) + (camera_ahead + distance) * ahead
            for o, offset in enumerate(MAP_OFFSETS_RAD):
                arena.place(np.array([x, y, heading + offset]), np.array([*leader_xy, heading]))
                frame, truth = arena.render_frame(), arena.ground_truth()
                info = {
                    "gt_action": truth.gt_action,
                    "visible": truth.visible,
                    "leader_distance": truth.distance,
                }
                for name, controller in controllers.items():
                    controller.reset()
                    chosen = controller.act(frame)
                    cells[name][d][o].append((Action(oracles[name].act(None, info)).name, chosen.name))
    return {name: [[_cell(pairs) for pairs in row] for row in rows] for name, rows in cells.items()}


def _cell(pairs: list[tuple[str, str]]) -> dict:
    """(Oracle's, model's) action names of one cell -> their counts and the share agreeing."""
    oracle, model = [p[0] for p in pairs], [p[1] for p in pairs]
    return {
        "oracle": {a: oracle.count(a) for a in sorted(set(oracle))},
        "model": {a: model.count(a) for a in sorted(set(model))},
        "agree": sum(a == b for a, b in pairs) / len(pairs),
    }


def most_frequent(counts: dict[str, int]) -> str:
    """The action name with the largest count (on ties, the last in alphabetical order)."""
    return max(counts, key=lambda a: (counts[a], a))


def plot_maps(maps: dict, shipped: str, path: Path) -> Path:
    """One panel per action set: each cell's agreement with the Oracle (colour) and the
    model's most frequent decision (text)."""
    import matplotlib.pyplot as plt

    short = {"AHEAD": "A", "RIGHT": "R", "LEFT": "L", "STOP": "S", "SPIN_RIGHT": "sR", "SPIN_LEFT": "sL"}
    fig, axes = plt.subplots(1, len(maps), figsize=(3.6 * len(maps), 4.0), squeeze=False)
    for ax, (name, rows) in zip(axes[0], maps.items(), strict=True):
        agree = np.array([[cell["agree"] for cell in row] for row in rows])
        image = ax.imshow(agree, vmin=0, vmax=1, cmap="RdYlGn", origin="lower", aspect="auto")
        for d, row in enumerate(rows):
            for o, cell in enumerate(row):
                top, oracle = most_frequent(cell["model"]), most_frequent(cell["oracle"])
                ax.text(o, d, f"{short[top]}\n({short[oracle]})", ha="center", va="center", fontsize=7)
        ax.set_xticks(range(len(MAP_OFFSETS_RAD)), [f"{v:+.1f}" for v in MAP_OFFSETS_RAD])
        ax.set_yticks(range(len(MAP_DISTANCES_M)), [f"{v:g}" for v in MAP_DISTANCES_M])
        ax.set_title(f"{name} actions" + (" (shipped)" if name == shipped else ""), fontsize=9)
    axes[0][0].set_ylabel("leader ahead of the camera (m)")
    fig.supxlabel("follower turned in place (rad; +: the leader appears to the right)", fontsize=9)
    fig.colorbar(image, ax=axes[0].tolist(), label="share agreeing with the Oracle")
    fig.suptitle("Decisions on still views: the model's most frequent (the Oracle's)", fontsize=9)
    save(fig, path)
    return path


def confusion(seen: list, action_values: list[int]) -> dict[str, list[list[int]]]:
    """Per band, counts[i][j]: steps where the Oracle chose action_values[i] and the model
    action_values[j]."""
    index = {a: k for k, a in enumerate(action_values)}
    out = {b: np.zeros((len(action_values), len(action_values)), dtype=np.int64) for b in BANDS}
    for band, wanted, chosen, _ in seen:
        out[band][index[wanted], index[chosen]] += 1
    return {b: m.tolist() for b, m in out.items()}


def summary(seen: list, ends: list, action_values: list[int]) -> dict:
    """The report of one action set (see the module docstring)."""
    names = [Action(a).name for a in action_values]
    counts = confusion(seen, action_values)
    per_band = {}
    for band in BANDS:
        m = np.asarray(counts[band])
        per_band[band] = {"steps": int(m.sum()), "agree": float(np.trace(m) / m.sum()) if m.sum() else None}
    wrong = [
        {"band": b, "oracle": names[i], "model": names[j], "steps": n, "of_oracle_row": n / sum(row)}
        for b in BANDS
        for i, row in enumerate(counts[b])
        for j, n in enumerate(row)
        if i != j and n
    ]
    wrong.sort(key=lambda w: (-w["steps"], w["band"], w["oracle"], w["model"]))
    not_turning = {}
    for turn in (Action.LEFT, Action.RIGHT):
        rows = [(b, w, c) for b, w, c, _ in seen if w == turn]
        kept = sum(c in (Action.AHEAD, Action.STOP) for _, _, c in rows)
        not_turning[turn.name] = {"steps": len(rows), "share": kept / len(rows) if rows else None}
    for band in BANDS:
        per_band[band].update(turns_and_gaps([row for row in seen if row[0] == band]))
    lost = [band for _, was_lost, band, _ in ends if was_lost]
    lost_at = [d for _, was_lost, _, d in ends if was_lost and d is not None]
    return {
        "actions": names,
        "follow_steps_mean": float(np.mean([s for s, *_ in ends])),
        "episodes": len(ends),
        "bands": per_band,
        "confusion": counts,
        "top_disagreements": wrong[:TOP],
        "turns_answered_without_turning": not_turning,
        "lost": {
            "episodes": len(lost),
            **{b: lost.count(b) for b in BANDS},
            "never_seen": lost.count(None),
            "last_seen_m": _spread(lost_at),
        },
    }


TURN_SIDE = {Action.LEFT: -1, Action.SPIN_LEFT: -1, Action.RIGHT: 1, Action.SPIN_RIGHT: 1}


def turns_and_gaps(rows: list) -> dict:
    """Of (band, Oracle's action, model's action, value gap) rows: the share of the Oracle's
    turns the model answered by turning the other way, and the median difference between
    the model's two best candidate values (how clearly it chose)."""
    turns = [(w, c) for _, w, c, _ in rows if w in (Action.LEFT, Action.RIGHT)]
    other_way = sum(TURN_SIDE.get(Action(c), 0) == -TURN_SIDE[Action(w)] for w, c in turns)
    return {
        "oracle_turns": len(turns),
        "turned_the_other_way": other_way / len(turns) if turns else None,
        "value_gap_median": float(np.median([g for *_, g in rows])) if rows else None,
    }


def _spread(values: list[float]) -> dict | None:
    """min, median and max of ``values`` (m), or None."""
    if not values:
        return None
    return {"min": float(min(values)), "median": float(np.median(values)), "max": float(max(values))}


def print_report(name: str, shipped: bool, report: dict) -> None:
    mark = " (shipped)" if shipped else ""
    bands = ", ".join(
        f"{b} {r['agree']:.0%} of {r['steps']}" for b, r in report["bands"].items() if r["steps"]
    )
    print(f"{name}{mark}: {report['follow_steps_mean']:.1f} follow steps; agrees with the Oracle: {bands}")
    if "leader_distance_m" in report:
        print(
            f"  the leader in sight at {report['leader_distance_m']['mean']:.2f} m from the camera on average"
        )
    for w in report["top_disagreements"]:
        print(
            f"  {w['band']:4s} Oracle {w['oracle']:10s} -> model {w['model']:10s} "
            f"{w['steps']:5d} steps ({w['of_oracle_row']:.0%} of the Oracle's)"
        )
    turns = report["turns_answered_without_turning"]
    print(
        "  the Oracle's turns answered with AHEAD or STOP: "
        + ", ".join(f"{k} {v['share']:.0%} of {v['steps']}" for k, v in turns.items() if v["steps"])
    )
    print(
        "  the Oracle's turns answered with the other turn, and the median gap of the two best values: "
        + ", ".join(
            f"{b} {r['turned_the_other_way']:.0%} of {r['oracle_turns']}, {r['value_gap_median']:.4f}"
            for b, r in report["bands"].items()
            if r["steps"] and r["oracle_turns"]
        )
    )
    lost = report["lost"]
    where = lost["last_seen_m"]
    at = f" ({where['min']:.2f}-{where['max']:.2f} m, median {where['median']:.2f})" if where else ""
    print(
        f"  lost the leader in {lost['episodes']} of {report['episodes']} episodes, last seen: "
        + ", ".join(f"{b} {lost[b]}" for b in BANDS)
        + at
    )


def print_map(name: str, rows: list) -> None:
    print(f"  still views, {name}: the model's most frequent decision (share agreeing with the Oracle)")
    print("  " + " " * 7 + "".join(f"{o:>18.1f}" for o in MAP_OFFSETS_RAD))
    for distance, row in zip(MAP_DISTANCES_M, rows, strict=True):
        cells = [f"{most_frequent(c['model'])} ({c['agree']:.0%})" for c in row]
        print(f"  {distance:5.2f} m" + "".join(f"{c:>18s}" for c in cells))


def main() -> None:
    plan = diagnosis_plan(__doc__, "failure_modes")
    out, episodes, max_steps = plan.out, plan.episodes, plan.max_steps
    with Provenance() as run:
        with tempfile.TemporaryDirectory() as tmp:
            shipped = select_models(default_recording(Path(tmp) / "logs", plan.runs, plan.frames), plan.grid)
        sets = {}
        maps = decision_map(shipped.models, 2 if plan.quick else MAP_POSES)
        for name, model in shipped.models.items():
            seen, ends, distances = episode_steps(model, episodes, max_steps)
            action_values = [int(a) for a in DivaController(model).actions]
            sets[name] = {
                **summary(seen, ends, action_values),
                "leader_distance_m": {
                    "mean": float(np.mean(distances)),
                    "median": float(np.median(distances)),
                },
                "decision_map": maps[name],
            }
            print_report(name, name == shipped.shipped, sets[name])
            print_map(name, maps[name])
    figure = plot_maps(maps, shipped.shipped, out.with_suffix(".png"))
    report = {
        "episodes": episodes,
        "seed": EVAL_SEED,
        "max_steps": max_steps,
        "decision_map": {
            "distances_m": list(MAP_DISTANCES_M),
            "offsets_rad": list(MAP_OFFSETS_RAD),
            "poses": 2 if plan.quick else MAP_POSES,
        },
        "bands_m": {
            "near": [0.0, ORACLE_STOP_DISTANCE],
            "mid": [ORACLE_STOP_DISTANCE, FAR_M],
            "far": [FAR_M, None],
        },
        "shipped": shipped.shipped,
        "sets": sets,
    }
    write_report(out, report, run)
    print(f"wrote {out} and {figure}")


if __name__ == "__main__":
    main()
