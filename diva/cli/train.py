"""``diva train``: a value model from logs (sim or real), every setting chosen from the logs alone."""

from __future__ import annotations

import argparse

from diva.cli.common import (
    LOGS_HELP,
    CommandError,
    between,
    bounded,
    check_model_output,
    load_logs,
    non_negative,
    path,
    positive,
)


def add_parser(sub, sources) -> None:
    p = sub.add_parser(
        "train",
        help="learn a value model from logs (sim or real); every setting chosen from the logs alone",
        parents=[sources],
    )
    p.add_argument("logs", nargs="+", help=LOGS_HELP)
    p.add_argument(
        "--out",
        required=True,
        type=path,
        help="model path (.npz; a readable .json copy is written beside it)",
    )
    _add_setting_options(p)
    _add_paper_options(p)
    p.set_defaults(func=run)


def _add_setting_options(p) -> None:
    """What the selection chooses: each one given is fixed; with all of them, nothing is selected."""
    from arena.actions import ACTION_SETS
    from diva.method.features import BLOCKS

    group = p.add_argument_group("settings (default: chosen from the logs; all given: no selection)")
    group.add_argument(
        "--actions",
        choices=("auto", *ACTION_SETS),
        default="auto",
        help="action set (default auto: the one the selection criterion scores best)",
    )
    group.add_argument(
        "--threshold",
        type=positive(int),
        help="detector threshold (default: selected; with --paper 20, or 100 for hessian)",
    )
    group.add_argument("--C", type=between(1e-12, 1e12), help="RankSVM C (default: selected)")
    group.add_argument(
        "--wrap", action=argparse.BooleanOptionalAction, help="the transition model's shift wraps round"
    )
    group.add_argument(
        "--scale-search",
        action=argparse.BooleanOptionalAction,
        help="value each candidate view at its best zoom (paper actions only)",
    )
    group.add_argument(
        "--block", type=int, choices=BLOCKS, default=4, help="block size d of the feature grid (px)"
    )


def _add_paper_options(p) -> None:
    """The paper's pipeline and its lesions."""
    from diva.method.features import DETECTORS

    group = p.add_argument_group("the paper's pipeline")
    group.add_argument(
        "--paper",
        action="store_true",
        help="the paper's pipeline instead: FAST threshold 20, C by leave-one-out tau, paper actions",
    )
    group.add_argument(
        "--method",
        choices=("diva", "reg"),
        default="diva",
        help="RankSVM (diva) or ridge (reg, implies --paper)",
    )
    group.add_argument("--detector", choices=DETECTORS, default="fast", help="other than fast: with --paper")
    group.add_argument(
        "--alpha", type=between(1e-12, 1e12), help="ridge alpha (default: chosen by leave-one-out tau)"
    )
    group.add_argument(
        "--noisy",
        type=bounded(0, 1000),
        default=0,
        help="NOISY lesion (implies --paper): prepend N simulated irrelevant views to each trajectory",
    )
    group.add_argument(
        "--noisy-frames",
        help="NOISY lesion with your own irrelevant frames (an image folder; implies --paper)",
    )
    group.add_argument("--seed", type=non_negative(int), default=0, help="seed of the NOISY lesion's views")


def run(args) -> int:
    check_model_output(args.out, tuple(args.logs))
    trajs = load_logs(args, args.logs)
    paper = args.paper or args.method == "reg" or args.noisy or args.noisy_frames
    if paper:
        return train_paper(args, trajs)
    if args.detector != "fast":
        raise CommandError("the selection tunes FAST thresholds: pass --paper to train with another detector")
    return train_selected(args, trajs)


def train_selected(args, trajs) -> int:
    """The shipped pipeline: every setting not given chosen by held-out displacement
    accuracy; with every setting given, or with one run, no selection runs."""
    from diva.method.selection import single_run_settings

    given = _given_settings(args)
    if given is not None:
        return _fit_and_save(args, trajs, given, "every setting was given")
    if len(trajs) < 2:
        settings = single_run_settings(args.actions, args.threshold, args.C, args.wrap, args.scale_search)
        print(
            "one run: nothing can be held out to choose by, so the settings not given take the ones "
            f"the selection chooses most often: {settings.describe()} (give --actions, --threshold, "
            "--C, --wrap and --scale-search to set them; record two runs or more to select them)"
        )
        return _fit_and_save(args, trajs, settings, "one run: nothing could be held out")
    return _select_and_save(args, trajs)


def _given_settings(args):
    """The settings when every one was given (the scale search only for the paper's actions,
    which alone may search), else None."""
    from diva.method.selection import Settings

    search_needed = args.actions == "paper"
    if args.actions == "auto" or None in (args.threshold, args.C, args.wrap):
        return None
    if search_needed and args.scale_search is None:
        return None
    if args.actions == "speed" and args.scale_search:
        raise CommandError(
            "--scale-search: the speed actions hold STOP, whose view a zoom would equal AHEAD's"
        )
    scales = _scales(bool(args.scale_search))
    return Settings(args.actions, args.threshold, args.C, args.wrap, scales)


def _scales(search: bool) -> tuple[float, ...]:
    from diva.method.selection import SCALE_SEARCH

    return SCALE_SEARCH if search else (1.0,)


def _select_and_save(args, trajs) -> int:
    from tqdm import tqdm

    from diva.method.selection import SelectionGrid, select_pipeline

    fixed = {}
    if args.threshold is not None:
        fixed["thresholds"] = (args.threshold,)
    if args.C is not None:
        fixed["Cs"] = (args.C,)
    if args.wrap is not None:
        fixed["wraps"] = (args.wrap,)
    if args.scale_search is not None:
        fixed["searches"] = (_scales(args.scale_search),)
    grid = SelectionGrid(block=args.block, **fixed)
    with tqdm(total=len(grid.thresholds), desc="selection", unit="threshold", disable=args.quiet) as bar:
        selection = select_pipeline(trajs, args.actions, grid, bar.update)
    best = selection.best
    saved = selection.model.save(args.out, notes=_notes(args, trajs, selection.as_dict()))
    print(
        f"trained DiVA on {_runs(trajs)}; chosen from the logs alone (held-out displacement "
        f"accuracy {best.accuracy:.3f}): actions={selection.actions}, FAST threshold={best.threshold}, "
        f"C={best.C:g}, wrap={best.wrap}; saved {saved} and {saved.with_suffix('.json')}"
    )
    _explain(args, best.accuracy, selection.actions)
    _warn_if_blind(selection.model, selection.blind_share)
    return 0


def _fit_and_save(args, trajs, settings, why: str) -> int:
    from diva.method.selection import SelectionGrid, fit_settings, keypointless_share

    model, X = fit_settings(trajs, settings, SelectionGrid(block=args.block))
    notes = _notes(args, trajs, None)
    notes["not_selected"] = why
    saved = model.save(args.out, notes=notes)
    print(
        f"trained DiVA on {_runs(trajs)} with no selection ({why}): {settings.describe()}; "
        f"saved {saved} and {saved.with_suffix('.json')}"
    )
    _warn_if_blind(model, keypointless_share(X))
    return 0


def _runs(trajs) -> str:
    return f"{len(trajs)} trajector{'y' if len(trajs) == 1 else 'ies'}"


def _notes(args, trajs, selection: dict | None) -> dict:
    return {
        "method": "diva",
        "pipeline": "selected" if selection is not None else "given",
        "logs": [str(p) for p in args.logs],
        "trajectories": len(trajs),
        "selection": selection,
    }


def _explain(args, accuracy: float, actions: str) -> None:
    """What the criterion's value meant in the simulated lab, on standard error."""
    import sys

    from diva.method.selection import explain_accuracy

    if not args.quiet:
        print(explain_accuracy(accuracy, actions), file=sys.stderr)


def _warn_if_blind(model, share: float) -> None:
    """A warning when the model sees nothing: ``share`` of the frames without a keypoint,
    or no weight at all."""
    import warnings

    import numpy as np

    if share >= 0.5:
        warnings.warn(
            f"{100 * share:.0f}% of the frames have no FAST keypoint at threshold "
            f"{model.features.threshold}: the model is blind on them; lower --threshold "
            "(the selection tries 20 to 200)",
            stacklevel=2,
        )
    if not np.any(model.weights):
        warnings.warn(
            "every weight of the model is zero: it gives every view the same value and always drives AHEAD",
            stacklevel=2,
        )


def train_paper(args, trajs) -> int:
    """The paper's pipeline: the detector's default threshold unless given (FAST 20, the
    fast-Hessian's 100), C by leave-one-out tau."""
    from diva.experiments.recording import irrelevant_views
    from diva.experiments.training import add_noise, train
    from diva.method.features import KeypointGrid
    from diva.sources.read import read_trajectory

    if args.actions not in ("auto", "paper"):
        raise CommandError("the paper's pipeline has the paper's actions: drop --actions or --paper")
    features = KeypointGrid(args.detector, args.block, args.threshold)
    noisy = bool(args.noisy or args.noisy_frames)
    if args.noisy_frames:
        trajs = add_noise(trajs, read_trajectory(args.noisy_frames).frames)
    elif args.noisy:
        trajs = add_noise(trajs, irrelevant_views(args.noisy * len(trajs), seed=args.seed))
    value = args.C if args.method == "diva" else args.alpha
    if value is None and len(trajs) < 2:
        raise CommandError("choosing C by leave-one-trajectory-out needs two trajectories; pass --C/--alpha")
    trained = train(trajs, args.method, features, value)
    notes = {
        "method": ("noisy-" if noisy else "") + args.method,
        "pipeline": "paper",
        "logs": [str(p) for p in args.logs],
        "trajectories": len(trajs),
    }
    if trained.selection is not None:
        notes["selection"] = {"values": trained.selection.values, "mean_tau": trained.selection.mean_tau}
    saved = trained.model.save(args.out, notes=notes)
    how = "chosen by leave-one-trajectory-out Kendall tau" if trained.selection else "given"
    label = {"diva": "DiVA", "reg": "REG-DiVA"}[args.method]
    label = f"NOISY-{label}" if noisy else label
    print(
        f"trained {label} (the paper's pipeline) on {len(trajs)} trajectories ({features!r}), "
        f"{trained.param}={trained.value:g} ({how}); saved {saved} and {saved.with_suffix('.json')}"
    )
    return 0
