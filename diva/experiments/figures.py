"""The paper's figures 3-6, drawn with matplotlib (Agg) into PNG files."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def save(fig, path: Path) -> None:
    """Write a figure as PNG through a temporary file of its own, renamed when complete."""
    from diva.fileio import atomic_write

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    atomic_write(Path(path), lambda f: fig.savefig(f, dpi=110, format="png"))
    plt.close(fig)


METHOD_LABELS = {"diva": "DiVA", "noisy": "NOISY-DiVA", "reg": "REG-DiVA"}


def fig3_histogram(
    follow: dict[str, list[int]],
    path: Path,
    cap: int,
    title: str = "Fig. 3: following a Braitenberg leader",
) -> Path:
    """Histogram of consecutive follow steps per controller."""
    names = list(follow)
    bins = np.arange(0, cap + 20, 20)
    fig, axes = plt.subplots(1, len(names), figsize=(3.0 * len(names), 3.0), sharey=True)
    for ax, name in zip(np.atleast_1d(axes), names, strict=True):
        steps = np.asarray(follow[name])
        ax.hist(steps, bins=bins, color="tab:blue" if "DiVA" in name else "tab:gray", edgecolor="white")
        ax.axvline(60, color="tab:red", lw=1, ls="--")
        ax.set_title(f"{name}\nmean {steps.mean():.0f}, >60: {100 * (steps > 60).mean():.0f}%", fontsize=8)
        ax.set_xlabel("follow steps")
    np.atleast_1d(axes)[0].set_ylabel("episodes")
    fig.suptitle(f"{title}\n(follow steps: in sight, until lost for 3 steps; dashed: 60)", fontsize=10)
    fig.tight_layout()
    save(fig, path)
    return path


def fig4_values(loo: dict[str, dict], path: Path) -> Path:
    """Leave-one-out value curves V_i along t, one panel per method."""
    fig, axes = plt.subplots(1, len(loo), figsize=(4.0 * len(loo), 3.2))
    for ax, (method, res) in zip(np.atleast_1d(axes), loo.items(), strict=True):
        for v in res["values"]:
            v = np.asarray(v)
            ax.plot((v - v.mean()) / (v.std() or 1.0), lw=0.8)
        ax.set_title(f"{METHOD_LABELS[method]} (mean tau {np.mean(res['tau']):.2f})", fontsize=9)
        ax.set_xlabel("t (steps)")
    np.atleast_1d(axes)[0].set_ylabel("held-out V (standardised)")
    fig.suptitle("Fig. 4: leave-one-out value along the training trajectories", fontsize=10)
    fig.tight_layout()
    save(fig, path)
    return path


def fig5_policy(loo: dict[str, dict], path: Path, mode: str, show: int = 4) -> Path:
    """The held-out policy along t (AHEAD on the line, RIGHT above, LEFT below) and the
    ground truth beneath it, for the first ``show`` trajectories."""
    offset = {0: 0.0, 1: 0.3, 2: -0.3}
    fig, axes = plt.subplots(1, len(loo), figsize=(4.2 * len(loo), 3.6), sharey=True)
    for ax, (method, res) in zip(np.atleast_1d(axes), loo.items(), strict=True):
        for i in range(min(show, len(res["values"]))):
            base = 2.0 * i
            pol = np.asarray(res["policy"][mode][i])
            gt = np.asarray(res["gt_action"][i])
            vis = np.asarray(res["visible"][i], dtype=bool)
            t = np.arange(len(pol))
            ax.scatter(
                t, base + 1.0 + np.vectorize(offset.get)(pol), marker="x", s=6, color="tab:blue", lw=0.6
            )
            ax.scatter(t[vis], base + np.vectorize(offset.get)(gt[vis]), marker=".", s=4, color="tab:green")
            ax.scatter(t[~vis], np.full((~vis).sum(), base), marker=".", s=2, color="lightgray")
        acc = np.nanmean([a for a in res["accuracy"][mode] if a is not None])
        ax.set_title(f"{METHOD_LABELS[method]} ({mode}): accuracy {acc:.2f}", fontsize=9)
        ax.set_xlabel("t (steps)")
        ax.set_yticks([])
    fig.suptitle(
        "Fig. 5: held-out policy (x, upper) against ground truth (dots; grey: leader not visible)",
        fontsize=10,
    )
    fig.tight_layout()
    save(fig, path)
    return path


def fig6_weights(weights: dict[str, np.ndarray], path: Path) -> Path:
    """Heatmaps of |w| over the 60 x 80 grid for each method."""
    fig, axes = plt.subplots(1, len(weights), figsize=(4.0 * len(weights), 3.0))
    for ax, (method, w) in zip(np.atleast_1d(axes), weights.items(), strict=True):
        a = np.abs(np.asarray(w))
        im = ax.imshow(a / (a.max() or 1.0), cmap="magma", interpolation="nearest")
        ax.set_title(METHOD_LABELS[method], fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.colorbar(im, ax=list(np.atleast_1d(axes)), shrink=0.8, label="|w| / max")
    fig.suptitle("Fig. 6: relevance of image regions to the value function", fontsize=10)
    save(fig, path)
    return path


def selection_curves(selection: dict, path: Path) -> Path:
    """The selection criterion and leave-one-out tau against the FAST threshold (the best C
    and wrap at each threshold), per action set, with the chosen candidate marked."""
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.2), sharex=True)
    for actions, candidates in selection["candidates"].items():
        thresholds = sorted({c["threshold"] for c in candidates})
        best = [
            max((c for c in candidates if c["threshold"] == t), key=lambda c: c["accuracy"])
            for t in thresholds
        ]
        axes[0].plot(thresholds, [c["accuracy"] for c in best], marker="o", label=f"actions={actions}")
        axes[1].plot(thresholds, [c["tau"] for c in best], marker="o", label=f"actions={actions}")
    chosen = selection["best"]
    axes[0].scatter(
        [chosen["threshold"]],
        [chosen["accuracy"]],
        s=120,
        facecolors="none",
        edgecolors="tab:red",
        label="chosen",
        zorder=3,
    )
    axes[0].set_ylabel("held-out displacement accuracy")
    axes[1].set_ylabel("held-out Kendall tau (V, -t)")
    for ax in axes:
        ax.set_xlabel("FAST threshold")
        ax.legend(fontsize=7)
    fig.suptitle("Model selection from the logs alone (best C and wrap at each threshold)", fontsize=10)
    fig.tight_layout()
    save(fig, path)
    return path
