"""The documentation's generated parts: the environments' specifications (from the envs'
docstrings) and every results table (from the committed results files), written as
Markdown under ``docs/_generated/`` before each build, so that no number is typed by hand.

    python docs/generate.py      # what docs/conf.py does before sphinx-build
"""

from __future__ import annotations

import inspect
import json
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results" / "results.json"
BENCH = ROOT / "benchmarks" / "results"


def _load(path: Path) -> dict:
    return json.loads(path.read_text())


def table(header: list[str], rows: list[list]) -> str:
    """A Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def with_ci(s: dict, key: str = "mean") -> str:
    lo, hi = s[f"{key}_ci"]
    return f"{s[key]:.1f} ({lo:.1f}–{hi:.1f})"


def provenance(data: dict) -> str:
    """Where a results file's figures were measured, as its ``provenance`` field says."""
    p = data.get("provenance")
    if not p:
        return (
            "*Measured before the results files recorded their provenance "
            "(the commit that wrote the file is in `git log`).*\n"
        )
    steal = p.get("steal_s")
    steal_text = f", {steal:.0f} s of CPU stolen by the host" if steal is not None else ""
    return (
        f"*Measured at commit `{p['commit']}` on {p['cores']} cores ({p['cpu']}), "
        f"{p['cpu_s']:.0f} s of CPU{steal_text}.*\n"
    )


# --------------------------------------------------------------------------------------------
# the environments
# --------------------------------------------------------------------------------------------
def env_spec(cls) -> str:
    """An env's docstring as Markdown, its sections one heading level down."""
    text = inspect.cleandoc(cls.__doc__)
    return "\n".join("#" + line if line.startswith("## ") else line for line in text.splitlines()) + "\n"


# --------------------------------------------------------------------------------------------
# results
# --------------------------------------------------------------------------------------------
def follow_table() -> str:
    """The shipped pipeline beside the paper's, the Oracles and the baselines."""
    r = _load(RESULTS)
    ev, held = r["evaluation"], r["held_out"]["evaluation"]
    from diva.experiments.paper import ORACLE_LABELS, SELECTED_LABELS

    oracle = {a: ev[name]["mean"] for a, name in ORACLE_LABELS.items()}
    held_oracle = {a: held[name]["mean"] for a, name in ORACLE_LABELS.items()}
    shipped = r["selected"]["shipped_actions"]

    def selected(actions: str) -> str:
        what = "(what `diva train` ships)" if actions == shipped else f"with the {actions} actions"
        return f"**DiVA-sel**, the shipped pipeline {what}"

    rows = []
    for name, label, actions in (
        ("DiVA", "DiVA, the paper's pipeline (forward controller, 5 % margin)", "paper"),
        *((label, selected(a), a) for a, label in SELECTED_LABELS.items()),
        ("Iterative DiVA-sel", "Iterative DiVA-sel (§5: + its own runs)", shipped),
        (ORACLE_LABELS["paper"], "Oracle (privileged: reads the ground truth)", "paper"),
        (ORACLE_LABELS["speed"], "STOP-Oracle (privileged: reads the ground truth)", "speed"),
        (ORACLE_LABELS["spin"], "STOP-and-spin Oracle (privileged: reads the ground truth)", "spin"),
        ("GoAhead", "GoAhead (π0)", "paper"),
        ("Random", "Random", "paper"),
    ):
        s, h = ev[name], held.get(name)
        share = f"{100 * s['mean'] / oracle[actions]:.0f} %" if "Oracle" not in name else ""
        held_text = with_ci(h) if h else ""
        held_share = f"{100 * h['mean'] / held_oracle[actions]:.0f} %" if h and "Oracle" not in name else ""
        rows.append(
            [label, actions, with_ci(s), share, f"{100 * s['share_over_60']:.0f} %", held_text, held_share]
        )
    header = ["controller", "actions", "mean (95 % CI), seeds 10000..", "of its Oracle", "> 60 steps"]
    header += ["held-out seeds 20000..", "of its Oracle"]
    return table(header, rows) + "\n" + provenance(r)


def paper_table() -> str:
    """The paper's three methods, the baselines and the controller variants."""
    r = _load(RESULTS)
    ev = r["evaluation"]
    rows = []
    for name, label in (
        ("DiVA", "**DiVA** (forward mode, 5 % margin)"),
        ("NOISY-DiVA", "NOISY-DiVA (irrelevant frames prepended)"),
        ("REG-DiVA", "REG-DiVA (ridge)"),
        ("GoAhead", "GoAhead (π0)"),
        ("Random", "Random"),
        ("Oracle", "Oracle (privileged: reads the ground truth)"),
        ("DiVA delayed margin=0", "DiVA, the paper's delayed mode (Eq. 4), no margin"),
        ("DiVA forward margin=0", "DiVA, forward mode, no margin"),
        ("DiVA forward margin=0.1", "DiVA, forward mode, 10 % margin"),
    ):
        if name in ev:
            s = ev[name]
            rows.append([label, with_ci(s), with_ci(s, "median"), f"{100 * s['share_over_60']:.0f} %"])
    out = table(["controller", "mean follow steps (95 % CI)", "median (95 % CI)", "> 60 steps"], rows)
    blocks = r.get("blocks", {})
    cells = [
        f"d = {d}: {b['mean_follow']:.1f}"
        for d, b in sorted(blocks.items(), key=lambda kv: int(kv[0]))
        if b["mean_follow"]
    ]
    if cells:
        out += (
            f"\nBlock size ({next(iter(blocks.values()))['episodes']} episodes each): "
            + "; ".join(cells)
            + ".\n"
        )
    return out


def leave_one_out_table() -> str:
    r = _load(RESULTS)
    rows = []
    for key, label in (("diva", "DiVA"), ("noisy", "NOISY-DiVA"), ("reg", "REG-DiVA")):
        loo, model = r["leave_one_out"][key], r["models"][key]
        acc = loo["accuracy"]
        rows.append(
            [
                f"{label} ({model['param']} = {model['value']:g})",
                f"{loo['mean_tau']:.2f}",
                f"{acc['forward']:.2f} / {acc['delayed']:.2f}",
                f"{loo['always_ahead_accuracy']:.2f}",
            ]
        )
    header = ["", "held-out Kendall τ(V, −t)", "policy accuracy, forward / delayed", "always-AHEAD"]
    return table(header, rows)


def selection_study_table() -> str:
    s = _load(BENCH / "selection_study.json")
    rows = []
    for actions, v in s["by_action_set"].items():
        rows.append(
            [
                f"{actions} ({len(v['rows'])} candidates)",
                f"{v['spearman_accuracy']:+.2f}",
                f"{v['spearman_tau']:+.2f}",
                f"{v['chosen_by_accuracy']['online_mean']:.1f}",
                f"{v['chosen_by_tau']['online_mean']:.1f}",
                f"{v['best_online_mean']:.1f}",
                f"{v['median_online_mean']:.1f}",
            ]
        )
    header = ["actions", "Spearman ρ: displacement accuracy", "leave-one-out τ", "the selection's choice"]
    header += ["τ's choice", "best of the grid", "grid median"]
    return table(header, rows) + "\n" + provenance(s)


def naive_protocols_table() -> str:
    from arena.actions import ACTION_SETS

    n = _load(BENCH / "naive_protocols.json")
    ev = n["evaluation"]
    rows = []
    for name, chosen in n["chosen"].items():
        for actions in ACTION_SETS:
            if f"{name} | {actions}" not in ev:  # measured before the spin set
                continue
            s = ev[f"{name} | {actions}"]
            share = 100 * s["mean"] / ev[f"Oracle | {actions}"]["mean"]
            rows.append([name, chosen["frames"], chosen["threshold"], actions, with_ci(s), f"{share:.0f} %"])
    header = ["naive logs", "frames", "FAST threshold", "actions", "follow steps (95 % CI)", "of its Oracle"]
    return table(header, rows) + "\n" + provenance(n)


def docking_table(name: str = "docking.json") -> str:
    d = _load(BENCH / name)
    rows = []
    for row in [r for r in d["rows"] if r["seed"] is None] + d.get("pooled", []):
        lo, hi = row["docked_share_ci"]
        to_dock = "-" if row["steps_to_dock_mean"] is None else f"{row['steps_to_dock_mean']:.1f}"
        method = row["method"].replace("Oracle", "Oracle (privileged)")
        if row.get("set_by_evaluation"):
            method += " (set by evaluation, not shipped: a diagnostic)"
        if row.get("ablation"):
            method += " (an ablation, not shipped)"
        steps = f"{row['env_steps']:,}" if row["env_steps"] else "-"
        docked = f"{100 * row['docked_share']:.0f} % ({100 * lo:.0f}–{100 * hi:.0f})"
        rows.append([method, row["observation"], steps, "yes" if row["reward"] else "no", docked, to_dock])
    header = [
        "controller",
        "observation",
        "env steps of data",
        "reward",
        "episodes docked (95 % CI)",
        "steps to dock",
    ]
    return table(header, rows) + "\n" + provenance(d)


def sb3_table() -> str:
    import numpy as np

    report = _load(BENCH / "sb3_baselines_combined.json")
    rows, groups = [], {}
    for row in report["rows"]:
        if row["seed"] is None:
            ci = row["mean_ci"]
            name = row["method"].replace("Oracle", "Oracle (privileged)")
            rows.append(
                [
                    name,
                    row["observation"],
                    f"{row['env_steps']:,}",
                    "no",
                    f"{row['mean']:.1f} ({ci[0]:.1f}–{ci[1]:.1f})",
                    "-",
                ]
            )
        else:
            groups.setdefault((row["method"], row["observation"], row["env_steps"]), []).append(row["mean"])
    for (method, observation, steps), means in sorted(
        groups.items(), key=lambda kv: (kv[0][2], kv[0][0], kv[0][1])
    ):
        seeds = " / ".join(f"{m:.1f}" for m in means)
        rows.append(
            [
                method,
                observation,
                f"{steps:,}",
                "yes",
                f"{float(np.mean(means)):.1f} (seeds {seeds})",
                len(means),
            ]
        )
    header = ["method", "observation", "env steps of data", "reward", "follow steps", "seeds"]
    return table(header, rows) + "\n" + provenance(report)


def priming_table(actions: str) -> str:
    p = _load(BENCH / "priming" / f"priming_{actions}.json")
    cells: dict[tuple, dict[int, str]] = {}
    for row in p["rows"]:
        if row["steps"] != row["budget"] and row["steps"] * 4 != row["budget"]:
            continue  # the quarter and the whole of each budget
        key = (row["algo"].upper(), row["pipeline"], row["reward"])
        seeds = f" ({row['seeds']} seeds)" if row["seeds"] != 5 else ""
        lo, hi = row["iqm_ci"]
        cells.setdefault(key, {})[row["steps"]] = f"{row['iqm']:.1f} [{lo:.1f}, {hi:.1f}]{seeds}"
    steps = sorted({s for c in cells.values() for s in c})
    names = {"env": "env", "shaping": "env + DiVA shaping", "replace": "DiVA alone (no env reward)"}
    rows = [
        [a, pipe, names[rew], *(c.get(s, "") for s in steps)] for (a, pipe, rew), c in sorted(cells.items())
    ]
    own = p["diva_iqm"]
    rows.append(
        [
            "DiVA's own controller",
            "",
            "none",
            *([""] * (len(steps) - 1)),
            f"{own['iqm']:.1f} (mean {own['mean']:.1f})",
        ]
    )
    header = ["agent", "pipeline", "reward", *(f"{s:,} steps" for s in steps)]
    return table(header, rows) + "\n" + provenance(p)


def detectors_table() -> str:
    d = _load(BENCH / "detectors.json")
    rows = []
    for name, row in d["detectors"].items():
        ratio = next(v for k, v in row.items() if k.startswith("time_vs_"))
        rows.append(
            [
                name,
                row["threshold"],
                f"{row['C']:g}",
                f"{row['tau']:.2f}",
                f"{row['accuracy']:.2f}",
                f"{row['keypoints_per_frame']:.1f}",
                f"{ratio:.0f}×",
                with_ci(row["follow"]),
            ]  # fmt: skip
        )
    rows.append(["Oracle (privileged)", "", "", "", "", "", "", with_ci(d["oracle"])])
    header = [
        "detector",
        "threshold",
        "C",
        "τ",
        "accuracy",
        "keypoints/frame",
        "time vs FAST",
        "follow steps",
    ]
    return table(header, rows) + "\n" + provenance(d)


def share_with_ci(row: dict) -> str:
    """A row's share of the Oracle, in %, with its 95 % interval."""
    lo, hi = row["share_ci"]
    return f"{100 * row['share']:.0f} % ({100 * lo:.0f}–{100 * hi:.0f})"


def _not_yet(name: str) -> str | None:
    if not (BENCH / f"{name}.json").exists():
        return f"*`python benchmarks/{name}.py` writes `benchmarks/results/{name}.json`; not yet run.*\n"
    return None


def train_speed_table() -> str:
    """diva train's time against the frames recorded."""
    if missing := _not_yet("train_speed"):
        return missing
    d = _load(BENCH / "train_speed.json")
    base = d["rows"][0]["train_s"]
    rows = [
        [f"{k}×", r["frames"], f"{r['read_s']:.1f} s", f"{r['train_s']:.1f} s", f"{r['train_cpu_s']:.1f} s",
         f"{r['train_s'] / base:.2f}×", r["settings"]]
        for k, r in zip(d["scales"], d["rows"], strict=True)
    ]  # fmt: skip
    header = ["recording", "frames", "read (wall)", "train (wall)", "train (CPU)", "vs 1×", "chosen"]
    f = d["features"]
    notes = (
        f"\nTraining time grows as frames^{d['growth_exponent']:.2f} (medians over {d['repeats']} repeats). "
        f"The nine thresholds' features from one FAST detection: {f['per_threshold_s'] / f['shared_s']:.1f}× "
        f"faster than a detection per threshold, the same counts. The whole command at 1× in a fresh "
        f"process (imports, reading, training): {_whole_command(d)}.\n\n"
    )
    return table(header, rows) + notes + provenance(d)


def _whole_command(d: dict) -> str:
    """The whole command's time: the median of repeats and its CPU seconds (older results
    files hold one wall time)."""
    if "whole_command_1x" not in d:
        return f"{d['whole_command_1x_s']:.1f} s wall"
    c = d["whole_command_1x"]
    return (
        f"{c['wall_s']:.1f} s wall, the median of {len(c['wall_s_all'])} runs "
        f"({min(c['wall_s_all']):.1f} to {max(c['wall_s_all']):.1f} s), {c['cpu_s']:.1f} s of CPU"
    )


def condition_grid_table() -> str:
    """The shipped model on every layout x leader against the Oracle of its actions."""
    if missing := _not_yet("condition_grid"):
        return missing
    d = _load(BENCH / "condition_grid.json")
    rows = [
        [c["layout"], c["leader"], with_ci(c["diva"]), with_ci(c["oracle"]),
         share_with_ci(c)]
        for c in d["cells"]
    ]  # fmt: skip
    header = ["layout", "leader", "DiVA follow steps (95 % CI)", "Oracle", "share of the Oracle (95 % CI)"]
    note = (
        f"\nThe shipped model: {d['settings']}; {d['episodes']} episodes per cell, seeds {d['seed']} on.\n\n"
    )
    return table(header, rows) + note + provenance(d)


def runs_recorded_table() -> str:
    """Follow steps against the naive runs recorded."""
    if missing := _not_yet("runs_recorded"):
        return missing
    d = _load(BENCH / "runs_recorded.json")
    rows = [
        [r["runs_per_protocol"], r["runs"], r["settings"], with_ci(r["diva"]),
         share_with_ci(r)]
        for r in d["rows"]
    ]  # fmt: skip
    header = [
        "runs of each protocol",
        "runs",
        "chosen",
        "follow steps (95 % CI)",
        "share of its Oracle (95 % CI)",
    ]
    note = (
        f"\nThe knee: {d['knee_runs_per_protocol']} runs of each protocol (the fewest within 5 points of "
        f"the best share). {d['episodes']} episodes per row, seeds {d['seed']} on.\n\n"
    )
    return table(header, rows) + note + provenance(d)


def lookahead_table() -> str:
    """The shipped model's follow steps at each lookahead depth."""
    if missing := _not_yet("lookahead"):
        return missing
    d = _load(BENCH / "lookahead.json")
    rows = [
        [r["lookahead"], with_ci(r["follow"]),
         share_with_ci(r)]
        for r in d["rows"]
    ]  # fmt: skip
    note = f"\nThe shipped model: {d['settings']}; {d['episodes']} episodes, seeds {d['seed']} on.\n\n"
    return (
        table(["lookahead", "follow steps (95 % CI)", "share of the Oracle (95 % CI)"], rows)
        + note
        + provenance(d)
    )


def failure_modes_table() -> str:
    """Each shipped model's online actions beside its Oracle's: agreement by distance band,
    the most frequent disagreement, the turns it did not take, and where it lost the leader."""
    if missing := _not_yet("failure_modes"):
        return missing
    d = _load(BENCH / "failure_modes.json")
    rows = []
    for name, s in d["sets"].items():
        bands = ", ".join(f"{b} {100 * r['agree']:.0f} %" for b, r in s["bands"].items() if r["steps"])
        top = s["top_disagreements"][0] if s["top_disagreements"] else None
        worst = (
            f"{top['band']}: {top['oracle']} → {top['model']} ({100 * top['of_oracle_row']:.0f} %)"
            if top
            else "none"
        )
        turns = s["turns_answered_without_turning"]
        kept = " / ".join(
            "-" if turns[k]["share"] is None else f"{100 * turns[k]['share']:.0f} %"
            for k in ("LEFT", "RIGHT")
        )
        lost = s["lost"]
        where = f"{lost['episodes']}: " + ", ".join(f"{b} {lost[b]}" for b in ("near", "mid", "far"))
        if spread := lost.get("last_seen_m"):
            where += f" ({spread['min']:.2f}-{spread['max']:.2f} m)"
        gap_of = {b: r.get("value_gap_median") for b, r in s["bands"].items()}
        gaps = " / ".join(
            "-" if gap_of.get(b) is None else f"{gap_of[b]:.4f}" for b in ("near", "mid", "far")
        )
        label = f"**{name}** (shipped)" if name == d["shipped"] else name
        rows.append([label, f"{s['follow_steps_mean']:.1f}", bands, worst, kept, gaps, where])
    header = [
        "actions", "follow steps", "agrees with the Oracle", "most frequent disagreement",
        "Oracle's LEFT / RIGHT not turned", "value gap near / mid / far", "lost (last seen)",
    ]  # fmt: skip
    m = d["bands_m"]
    note = (
        f"\n{d['episodes']} episodes per set, seeds {d['seed']} on, at most {d['max_steps']} steps; "
        f"bands of the leader's distance: near under {m['near'][1]:g} m (the Oracle's stop "
        f"distance), mid to {m['mid'][1]:g} m, far beyond. The value gap: the median "
        f"difference between the model's two best candidate values. The decision map: "
        f"{d['decision_map']['poses']} start poses per cell.\n\n"
    )
    return table(header, rows) + note + provenance(d)


def contact_table() -> str:
    """The paper set's follow steps with the Oracle (or AHEAD) deciding below each
    hand-over distance, and the model's agreement with the Oracle there."""
    if missing := _not_yet("contact"):
        return missing
    d = _load(BENCH / "contact.json")
    rows = [
        [f"{r['decider']} below {r['handover_m']:g} m" if r["handover_m"] else "the model alone",
         f"{r['follow_mean']:.1f}", share_with_ci(r)]
        for r in d["rows"]
    ]  # fmt: skip
    rows.append(["the Oracle alone", f"{d['oracle']['follow_mean']:.1f}", "100 %"])
    n = d["near"]
    per = ", ".join(f"{a} {100 * v:.0f} %" for a, v in n["agree_by_oracle_action"].items() if v is not None)
    low, high = n["distance_m"]["quartiles"]
    note = (
        f"\nThe paper set's model ({d['settings']}); {d['episodes']} episodes, seeds {d['seed']} on. "
        f"On the {n['frames']} frames the Oracle decided below {n['handover_m']:g} m, the model "
        f"agrees with it on {100 * n['agree']:.0f} % ({per}), where always AHEAD would on "
        f"{100 * n['always_ahead_agrees']:.0f} %; the leader is a median of "
        f"{n['distance_m']['median']:.2f} m away there (quartiles {low:.2f}–{high:.2f} m, camera "
        "to centre)."
    )
    if tau := d.get("value_vs_bearing"):  # reports from 39b17b4 on have none
        near, far = tau["near"], tau["far"]
        near["tau"], far["tau"] = (("n/a" if t["tau"] is None else f"{t['tau']:.2f}") for t in (near, far))
        note += (
            f" How well the model's value ranks the views by how centred the leader is (Kendall's "
            f"tau of V against -|bearing|, the frames in sight in that run): {near['tau']} on the "
            f"{near['frames']} frames nearer than {tau['handover_m']:g} m, {far['tau']} on the "
            f"{far['frames']} beyond."
        )
    note += "\n\n"
    header = ["who decides", "follow steps", "share of the Oracle (95 % CI)"]
    return table(header, rows) + note + provenance(d)


def speed_table(name: str) -> str:
    """A speed benchmark's figures: each beside its baseline of the same run, as ratios."""
    if missing := _not_yet(name):
        return missing
    data = _load(BENCH / f"{name}.json")
    header = ["measured", "figure", "baseline, same run", "ratio"]
    rows = [[r["what"], r["figure"], r["baseline"], f"{r['ratio']:.2f}×"] for r in data["rows"]]
    if all("ratio_quartiles" in r for r in data["rows"]):  # the spread over the run's paired repeats
        header.append("ratio's quartiles over the paired repeats")
        for row, r in zip(rows, data["rows"], strict=True):
            low, high = r["ratio_quartiles"]
            row.append(f"{low:.2f}–{high:.2f}× (n = {len(r['repeat_ratios'])})")
    return table(header, rows) + "\n" + provenance(data)


GENERATED: dict[str, Callable[[], str]] = {
    "follow.md": follow_table,
    "paper.md": paper_table,
    "leave_one_out.md": leave_one_out_table,
    "selection_study.md": selection_study_table,
    "naive_protocols.md": naive_protocols_table,
    "docking.md": docking_table,
    "docking_held_out.md": lambda: docking_table("docking_seed20000.json"),
    "sb3.md": sb3_table,
    "priming_paper.md": lambda: priming_table("paper"),
    "priming_speed.md": lambda: priming_table("speed"),
    "detectors.md": detectors_table,
    "train_speed.md": train_speed_table,
    "condition_grid.md": condition_grid_table,
    "runs_recorded.md": runs_recorded_table,
    "lookahead.md": lookahead_table,
    "failure_modes.md": failure_modes_table,
    "contact.md": contact_table,
}


def write_all(out: Path) -> list[Path]:
    """Write every generated page under ``out``; returns their paths."""
    from diva_gym.dock_env import DiVADockEnv
    from diva_gym.follow_env import DiVAFollowEnv

    out.mkdir(parents=True, exist_ok=True)
    pages = {
        **GENERATED,
        "follow_env.md": lambda: env_spec(DiVAFollowEnv),
        "dock_env.md": lambda: env_spec(DiVADockEnv),
    }
    for name in ("env_speed", "render_speed", "controller_speed", "ranksvm_speed", "drift_calibration"):
        pages[f"{name}.md"] = lambda name=name: speed_table(name)
    written = []
    for name, make in pages.items():
        path = out / name
        text = make()
        if not path.exists() or path.read_text() != text:
            path.write_text(text)
        written.append(path)
    return written


if __name__ == "__main__":
    for p in write_all(ROOT / "docs" / "_generated"):
        print(p.relative_to(ROOT))
