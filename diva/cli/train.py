"""``diva train``: a value model from logs (sim or real), every setting chosen from the logs alone."""

from __future__ import annotations

import argparse
import sys
import threading

from diva.cli.common import (
    LOGS_HELP,
    MAX_WORKERS,
    CommandError,
    between,
    bounded,
    check_model_output,
    load_logs,
    non_negative,
    path,
    usable_cores,
)


def add_parser(sub, sources) -> None:
    p = sub.add_parser(
        "train",
        help="learn a value model from logs (sim or real); every setting chosen from the logs alone",
        parents=[sources],
    )
    p.add_argument("logs", nargs="+", type=path, help=LOGS_HELP)
    p.add_argument(
        "--out",
        required=True,
        type=path,
        help="model path (.npz; a readable .json copy is written beside it)",
    )
    p.add_argument(
        "--workers",
        type=bounded(1, MAX_WORKERS),
        default=usable_cores(),
        help="processes that score the selection's thresholds (default: one per core this process may use; "
        "the same scores)",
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
        type=bounded(1, 100_000),
        help="detector threshold: FAST's and ORB's in [1, 255], hessian's in [1, 100000], sift takes "
        "none (default: selected; with --paper 20, or 100 for hessian)",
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
    group.add_argument(
        "--parked",
        action=argparse.BooleanOptionalAction,
        help="the target is parked, as a dock: an action set with STOP waits only at the goal, where "
        "the runs began (default: when every run was recorded for docking, diva record --task dock)",
    )


def _add_paper_options(p) -> None:
    """The paper's pipeline and its lesions."""
    from diva.method.features import DETECTORS

    group = p.add_argument_group("the paper's pipeline")
    group.add_argument(
        "--paper",
        action="store_true",
        help="the paper's pipeline instead: FAST threshold 20, C by leave-one-out tau, paper actions, "
        "the forward controller with a 5 %% margin (the paper's Eq. 4: diva run --mode delayed --margin 0)",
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
        type=path,
        help="NOISY lesion with your own irrelevant frames (an image folder; implies --paper)",
    )
    group.add_argument("--seed", type=non_negative(int), default=0, help="seed of the NOISY lesion's views")


def run(args) -> int:
    check_model_output(args.out, tuple(args.logs))
    _check_threshold(args.detector, args.threshold)
    paper = args.paper or args.method == "reg" or args.noisy or args.noisy_frames
    importing = threading.Thread(target=_import_the_method, daemon=True)
    importing.start()  # the method's imports (scikit-learn, SciPy) overlap the logs' decoding
    trajs = load_logs(args, args.logs, min_steps=2)
    importing.join()
    if paper:
        return train_paper(args, trajs)
    if args.detector != "fast":
        raise CommandError("the selection tunes FAST thresholds: pass --paper to train with another detector")
    return train_selected(args, trajs)


def step_rate(trajs: list, rate: float) -> float:
    """The rate (Hz) of the control steps trained on: ``rate``, unless the frames came slower
    than it, each then a step of its own (a 1 fps video at --rate 2 is 1 s a step): the
    median of the steps' intervals then says it."""
    import numpy as np

    from diva.sources.trajectory import EVERY_FRAME_SHARE

    gaps = np.concatenate([np.diff(t.times) for t in trajs if len(t) > 1] or [np.zeros(0)])
    gaps = gaps[gaps > 0]
    if len(gaps) == 0 or 1.0 / float(np.median(gaps)) >= EVERY_FRAME_SHARE * rate:
        return float(rate)
    return float(f"{1.0 / float(np.median(gaps)):.6g}")


def _check_threshold(detector: str, threshold: int | None) -> None:
    """Refuse a ``--threshold`` the detector does not take, before any log is read."""
    from diva.method.features import MAX_THRESHOLDS

    if threshold is None:
        return
    if detector == "sift":
        raise CommandError(f"--threshold: the sift detector takes none, got {threshold}")
    if threshold > MAX_THRESHOLDS[detector]:
        raise CommandError(
            f"--threshold: must be in [1, {MAX_THRESHOLDS[detector]}], got {threshold} "
            f"({detector}'s thresholds)"
        )


def _import_the_method() -> None:
    """Import what training needs (about 1.5 s, scikit-learn most of it); an import error
    is left for the import that needs it to raise."""
    try:
        import diva.method.pipeline  # noqa: F401
    except ImportError:
        pass


def train_selected(args, trajs) -> int:
    """The shipped pipeline: the flags read into one request, one call into the method,
    and what it hands back saved and printed."""
    from tqdm import tqdm

    from diva.method.pipeline import ONE_RUN, train_pipeline

    tqdm.monitor_interval = 0  # no monitor thread: the selection forks its workers

    request = _request(args)
    notes = {"logs": [str(p) for p in args.logs], "control_rate_hz": step_rate(trajs, args.rate)}
    out, quiet = args.out, args.quiet
    steps = request.steps(len(trajs))  # no bar when nothing is selected
    with tqdm(total=steps, desc="selection", unit="threshold", disable=quiet or not steps) as bar:
        trained = train_pipeline(trajs, request, bar.update, args.workers)
    if trained.not_selected == ONE_RUN:
        print(
            "one run: nothing can be held out to choose by, so the settings not given take the ones "
            f"the selection chooses most often: {trained.settings.describe()} (give --actions, "
            "--threshold, --C, --wrap and --scale-search to set them; record two runs or more to select them)"
        )
    saved = trained.model.save(out, notes={**trained.notes(), **notes})
    print(f"{trained.summary()}; saved {saved} and {saved.with_suffix('.json')}")
    if request.parked and trained.model.controller.stop_from is None and not quiet:
        print(
            f"--parked changes nothing for the {trained.settings.actions} actions: they never STOP",
            file=sys.stderr,
        )
    if trained.selection is not None and not quiet:
        _explain(trained.selection.best.accuracy, trained.selection.actions)
    for advice in (trained.more_runs(), trained.short_runs()):
        if advice is not None and not quiet:
            print(advice, file=sys.stderr)
    _warn_if_blind(trained.model, trained.blind_share)
    _warn_if_it_stops_short(trained.stops_short())
    return 0


def _request(args):
    """The flags of the shipped pipeline as a :class:`~diva.method.pipeline.TrainingRequest`."""
    from diva.method.pipeline import TrainingRequest

    try:
        return TrainingRequest(
            args.actions, args.threshold, args.C, args.wrap, args.scale_search, args.block, args.parked
        )
    except ValueError as exc:
        text = str(exc)
        raise CommandError(text.replace("scale_search: ", "--scale-search: ", 1)) from None


def _explain(accuracy: float, actions: str) -> None:
    """What the criterion's value meant in the simulated lab, on standard error."""
    import sys

    from diva.method.selection import explain_accuracy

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


def _warn_if_it_stops_short(warning: str | None) -> None:
    """The warning of a value that peaks past the runs' start (``TrainedPipeline.stops_short``)."""
    import warnings

    if warning is not None:
        warnings.warn(warning, stacklevel=3)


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
        "control_rate_hz": step_rate(trajs, args.rate),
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
