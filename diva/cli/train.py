"""``diva train``: a value model from logs (sim or real), every setting chosen from the logs alone."""

from __future__ import annotations

from diva.cli.common import LOGS_HELP, CommandError, check_output, load_logs, non_negative, path, positive


def add_parser(sub, sources) -> None:
    from arena.actions import ACTION_SETS
    from diva.method.features import BLOCKS, DETECTORS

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
    p.add_argument(
        "--actions",
        choices=("auto", *ACTION_SETS),
        default="auto",
        help="action set (default auto: the one the selection criterion scores best)",
    )
    p.add_argument(
        "--paper",
        action="store_true",
        help="the paper's pipeline instead: FAST threshold 20, C by leave-one-out tau, paper actions",
    )
    p.add_argument(
        "--method",
        choices=("diva", "reg"),
        default="diva",
        help="RankSVM (diva) or ridge (reg, implies --paper)",
    )
    p.add_argument("--detector", choices=DETECTORS, default="fast", help="other than fast: with --paper")
    p.add_argument(
        "--block", type=int, choices=BLOCKS, default=4, help="block size d of the feature grid (px)"
    )
    p.add_argument(
        "--threshold",
        type=positive(int),
        help="detector threshold (default: selected; with --paper 20, or 100 for hessian)",
    )
    p.add_argument("--C", type=positive(float), help="RankSVM C (default: selected)")
    p.add_argument("--alpha", type=positive(float), help="ridge alpha (default: chosen by leave-one-out tau)")
    p.add_argument(
        "--noisy",
        type=non_negative(int),
        default=0,
        help="NOISY lesion (implies --paper): prepend N simulated irrelevant views to each trajectory",
    )
    p.add_argument(
        "--noisy-frames",
        help="NOISY lesion with your own irrelevant frames (an image folder; implies --paper)",
    )
    p.add_argument("--seed", type=non_negative(int), default=0, help="seed of the NOISY lesion's views")
    p.set_defaults(func=run)


def run(args) -> int:
    from diva.method.model_file import model_path

    check_output(args.out, "--out")  # a folder, as given, before it becomes FOLDER.npz
    check_output(str(model_path(args.out)), "--out", tuple(args.logs))
    trajs = load_logs(args, args.logs)
    paper = args.paper or args.method == "reg" or args.noisy or args.noisy_frames
    if paper:
        return train_paper(args, trajs)
    if args.detector != "fast":
        raise CommandError("the selection tunes FAST thresholds: pass --paper to train with another detector")
    return train_selected(args, trajs)


def train_selected(args, trajs) -> int:
    """The shipped pipeline: every setting chosen by held-out displacement accuracy."""
    from tqdm import tqdm

    from diva.method.selection import SelectionGrid, select_pipeline

    if len(trajs) < 2:
        raise CommandError("the selection needs two runs or more (it holds runs out)")
    fixed = {}
    if args.threshold is not None:
        fixed["thresholds"] = (args.threshold,)
    if args.C is not None:
        fixed["Cs"] = (args.C,)
    grid = SelectionGrid(block=args.block, **fixed)
    with tqdm(total=len(grid.thresholds), desc="selection", unit="threshold", disable=args.quiet) as bar:
        selection = select_pipeline(trajs, args.actions, grid, bar.update)
    notes = {
        "method": "diva",
        "pipeline": "selected",
        "logs": [str(p) for p in args.logs],
        "trajectories": len(trajs),
        "selection": selection.as_dict(),
    }
    saved = selection.model.save(args.out, notes=notes)
    best = selection.best
    print(
        f"trained DiVA on {len(trajs)} trajectories; chosen from the logs alone (held-out displacement "
        f"accuracy {best.accuracy:.3f}): actions={selection.actions}, FAST threshold={best.threshold}, "
        f"C={best.C:g}, wrap={best.wrap}; saved {saved} and {saved.with_suffix('.json')}"
    )
    return 0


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
