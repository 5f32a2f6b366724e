"""What the paper set loses at contact: the Oracle's decisions handed in below a distance.

The paper set's model (the one the shipped pipeline selects for ``--actions paper`` on the
default recording, every setting from the logs alone) follows the Braitenberg leader in the
lab on the development seeds (10000 on, at most 300 steps). In each run of the same
episodes, whenever the leader is in sight and closer than a **hand-over distance** (m,
camera to the leader's centre), the paper Oracle decides in the model's place; elsewhere
the model decides. A hand-over of 0 m is the model alone. How far the follow steps rise
with the hand-over tells how much of the gap to the Oracle lies in the decisions at
contact, where the paper's actions cannot wait and the follower presses on the leader.

At every step where the Oracle decides (with the hand-over at :data:`NEAR_M`), the model's
own decision on that frame is kept beside the Oracle's: the share that agree, per action
of the Oracle, against the share that always going AHEAD would agree on (the Oracle's
AHEAD share), and the leader's distances there. One more run puts AHEAD in the Oracle's
place below that distance: what the turns at contact are worth. In that hand-over's run,
the value of every frame with the leader in sight is set beside the leader's bearing:
Kendall's tau of V against -|bearing| nearer than :data:`NEAR_M` and beyond it, i.e. how
well the value ranks the views by how centred the leader is, at contact and before it.
Ground truth serves this diagnosis only: nothing here changes a model.

    python benchmarks/contact.py [--episodes 100]
    python benchmarks/contact.py --quick    # a smoke run (CI)
"""

from __future__ import annotations

import multiprocessing as mp
import sys
import tempfile
from pathlib import Path

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _data import default_recording, diagnosis_plan, share_of_oracle  # noqa: E402
from _provenance import Provenance, write_report  # noqa: E402

import diva_gym  # noqa: E402, F401  (registers DiVAFollow-v0)
from arena.actions import Action  # noqa: E402
from diva.experiments.policies import OraclePolicy  # noqa: E402
from diva.experiments.protocol import EVAL_SEED, FOLLOW_ENV  # noqa: E402
from diva.method.controller import DivaController  # noqa: E402
from diva.method.selection import select_pipeline  # noqa: E402

HANDOVERS_M = (0.0, 0.2, 0.35, 0.45)  # m: the Oracle decides with the leader nearer than this
NEAR_M = 0.35  # the hand-over whose near frames are compared decision by decision
ORACLE_ALONE = float("inf")  # the Oracle decides at every step, the leader in sight or not


def handed_over(
    model, handover_m: float, episodes: int, max_steps: int, seed: int = EVAL_SEED, ahead: bool = False
):
    """The follow steps of each episode (seeds ``seed`` on) with the Oracle deciding where
    the leader is in sight and nearer than ``handover_m`` metres (with ``ahead``, AHEAD in
    its place; at :data:`ORACLE_ALONE`, everywhere: the Oracle's own episodes), and at
    those steps (the Oracle's action, the model's own decision on the frame, the leader's
    distance in m), and at every step with the leader in sight (its distance m, the frame's
    value V, |bearing| rad)."""
    controller = DivaController(model)
    oracle = OraclePolicy(controller.settings.actions)
    env = gym.make(FOLLOW_ENV, actions=controller.settings.actions, max_episode_steps=max_steps)
    follow, near, seen = [], [], []
    for episode in range(episodes):
        obs, info = env.reset(seed=seed + episode)
        controller.reset()
        while True:
            action, value = _act(controller, obs[:, :, 0])
            if info["visible"]:
                seen.append((float(info["leader_distance"]), value, abs(float(info["leader_bearing"]))))
            if handover_m == ORACLE_ALONE or (info["visible"] and info["leader_distance"] < handover_m):
                own, best = action, Action(int(oracle.act(obs, info)))
                action = Action.AHEAD if ahead else best
                controller.previous_action = action  # the step the robot made
                near.append((int(best), int(own), float(info["leader_distance"])))
            obs, _, terminated, truncated, info = env.step(int(action))
            if terminated or truncated:
                break
        follow.append(int(info["follow_steps"]))
    env.close()
    return follow, near, seen


def _act(controller: DivaController, frame) -> tuple[Action, float]:
    """``controller.act(frame)``, step for step, and the value V of the frame itself."""
    grid = controller.model.features(frame)
    controller.last_values = controller.values_of(grid)
    action = controller.decide(controller.last_values)
    controller.previous_action = action
    return action, controller.model.value_of_grid(grid)


def value_against_bearing(seen: list[tuple[float, float, float]], near_m: float = NEAR_M) -> dict:
    """Kendall's tau of V against -|bearing| over the frames ``seen`` (distance m, V,
    |bearing| rad) nearer than ``near_m`` and at or beyond it, with their counts (tau None
    for fewer than 2 frames): 1 when V ranks the views exactly by how centred the leader is."""
    from scipy.stats import kendalltau

    rows = np.array(seen, dtype=np.float64).reshape(-1, 3)
    out = {}
    for name, part in (("near", rows[:, 0] < near_m), ("far", rows[:, 0] >= near_m)):
        value, bearing = rows[part, 1], rows[part, 2]
        tau = float(kendalltau(value, -bearing)[0]) if len(value) >= 2 else None
        out[name] = {"frames": int(part.sum()), "tau": tau}
    return out


def agreement(near: list[tuple[int, int, float]], actions: tuple[Action, ...]) -> dict:
    """The model's decisions beside the Oracle's on the handed-over frames: the share that
    agree, per Oracle action, the share always-AHEAD agrees on, and the distances (m)."""
    oracle = np.array([n[0] for n in near], dtype=int)
    model = np.array([n[1] for n in near], dtype=int)
    distance = np.array([n[2] for n in near], dtype=np.float64)
    if not len(oracle):
        return {"frames": 0}
    per_action = {
        Action(a).name: float(np.mean(model[oracle == int(a)] == int(a)))
        if (oracle == int(a)).any()
        else None
        for a in actions
    }
    return {
        "frames": int(len(oracle)),
        "agree": float(np.mean(model == oracle)),
        "always_ahead_agrees": float(np.mean(oracle == int(Action.AHEAD))),
        "agree_by_oracle_action": per_action,
        "oracle_actions": {Action(a).name: int(np.sum(oracle == int(a))) for a in actions},
        "distance_m": {
            "median": float(np.median(distance)),
            "quartiles": [float(q) for q in np.percentile(distance, [25, 75])],
        },
    }


def _run(task):
    model, handover, ahead, episodes, max_steps = task
    follow, near, seen = handed_over(model, handover, episodes, max_steps, ahead=ahead)
    return follow, near, seen if handover == NEAR_M and not ahead else []


def measure(model, episodes: int, max_steps: int, workers: int = 2) -> dict:
    """Every hand-over's follow steps beside the Oracle's alone, AHEAD in the Oracle's place
    below :data:`NEAR_M`, and the near frames' agreement; the runs in ``workers`` processes."""
    runs = [(ORACLE_ALONE, False), *((h, False) for h in HANDOVERS_M), (NEAR_M, True)]
    tasks = [(model, handover, ahead, episodes, max_steps) for handover, ahead in runs]
    with mp.get_context("fork").Pool(workers) as pool:
        results = pool.map(_run, tasks)
    oracle = results[0][0]
    rows, near_frames, seen_frames = [], [], []
    for (handover, ahead), (follow, near, seen) in zip(runs[1:], results[1:], strict=True):
        if handover == NEAR_M and not ahead:
            near_frames, seen_frames = near, seen
        decider = "AHEAD" if ahead else "Oracle"
        rows.append({"handover_m": handover, "decider": decider, "follow_mean": float(np.mean(follow))})
        rows[-1].update({**share_of_oracle(follow, oracle), "follow_steps": follow})
        print(
            f"{decider} below {handover:.2f} m: {rows[-1]['follow_mean']:6.1f} follow steps, "
            f"{100 * rows[-1]['share']:.0f} % of the Oracle's {np.mean(oracle):.1f}",
            flush=True,
        )
    actions = DivaController(model).actions
    return {
        "oracle": {"follow_mean": float(np.mean(oracle)), "follow_steps": oracle},
        "rows": rows,
        "near": {"handover_m": NEAR_M, **agreement(near_frames, actions)},
        "value_vs_bearing": {"handover_m": NEAR_M, **value_against_bearing(seen_frames)},
    }


def main() -> None:
    plan = diagnosis_plan(__doc__, "contact")
    with Provenance() as run:
        with tempfile.TemporaryDirectory() as tmp:
            logs = default_recording(Path(tmp) / "logs", plan.runs, plan.frames)
            selection = select_pipeline(logs, "paper", plan.grid)
        settings = _settings(selection)
        print(f"paper set: {settings}")
        report = measure(selection.model, plan.episodes, plan.max_steps)
        near = report["near"]
        if near["frames"]:
            print(
                f"below {NEAR_M} m the model agrees with the Oracle on {100 * near['agree']:.0f} % of "
                f"{near['frames']} frames; always AHEAD would on {100 * near['always_ahead_agrees']:.0f} %; "
                f"median distance {near['distance_m']['median']:.2f} m"
            )
        tau = report["value_vs_bearing"]
        print(
            "Kendall tau of V against -|bearing|, the leader in sight: "
            + ", ".join(f"{k} {_tau(tau[k]['tau'])} ({tau[k]['frames']} frames)" for k in ("near", "far"))
        )
    head = {"episodes": plan.episodes, "seed": EVAL_SEED, "max_steps": plan.max_steps, "settings": settings}
    write_report(plan.out, {**head, **report}, run)
    print(f"wrote {plan.out}")


def _tau(tau: float | None) -> str:
    return "n/a" if tau is None else f"{tau:.3f}"


def _settings(selection) -> dict:
    """The selected candidate's settings, as JSON values."""
    best = selection.best
    return {"threshold": best.threshold, "C": best.C, "wrap": best.wrap, "scales": list(best.scales)}


if __name__ == "__main__":
    main()
