"""``diva record``: naive trajectories in the simulator (both robots GoAhead)."""

from __future__ import annotations

from diva.cli.common import MAX_TRAJECTORIES, CommandError, add_layout, bounded, non_negative, path

PROTOCOL_WORDS = {
    "both": "{n} go-ahead and {n} speed-mismatch",
    "go_ahead": "{n} go-ahead",
    "speed_mismatch": "{n} speed-mismatch",
    "undock": "{n} undocking",
}


def add_parser(sub) -> None:
    from diva.experiments.protocol import MAX_STEPS, RECORD_PROTOCOLS

    p = sub.add_parser("record", help="record naive trajectories in the simulator (both robots GoAhead)")
    p.add_argument(
        "--out", required=True, type=path, help="folder for the logs (traj_000, ..., speed_000, ...)"
    )
    existing = p.add_mutually_exclusive_group()
    existing.add_argument(
        "--append", action="store_true", help="add runs to a folder that holds some, numbered after them"
    )
    existing.add_argument(
        "--overwrite",
        action="store_true",
        help="replace what the folder holds (a complete new copy is renamed into place)",
    )
    p.add_argument(
        "--minari",
        metavar="ID",
        help="also write the folder's runs as this Minari dataset (namespace/name-v0)",
    )
    p.add_argument(
        "--trajectories", type=bounded(1, MAX_TRAJECTORIES), default=11, help="runs of each protocol"
    )
    p.add_argument("--steps", type=bounded(2, MAX_STEPS), default=128, help="frames of each run")
    p.add_argument("--seed", type=non_negative(int), default=0, help="seed of the first run")
    add_layout(p)
    p.add_argument(
        "--protocol",
        choices=RECORD_PROTOCOLS,
        default="both",
        help="go_ahead (the paper's), speed_mismatch (the leader slower or faster), or both "
        "(default: --trajectories of each); undock for the docking task",
    )
    p.add_argument(
        "--task",
        choices=("follow", "dock"),
        default="follow",
        help="dock: naive undocking runs for DiVADock-v0 (the dock drives away, the robot holds still)",
    )
    p.set_defaults(func=run)


def run(args) -> int:
    from tqdm import tqdm

    from diva.experiments.recording import record_logs

    if args.task == "dock":
        if args.protocol not in ("both", "undock"):
            raise CommandError(
                f"--protocol {args.protocol} is a follow protocol; --task dock records undock runs"
            )
        args.protocol = "undock"
    if args.minari:  # the dataset's id and the extra, checked before anything is recorded
        from diva.errors import LogError
        from diva.sources.minari_datasets import check_dataset_id, require_minari

        try:
            check_dataset_id(args.minari)
        except LogError as error:
            raise CommandError(f"--minari: {error}") from None
        require_minari()
    runs = args.trajectories * (2 if args.protocol == "both" else 1)
    with tqdm(total=runs, desc="recording", unit="traj", disable=args.quiet) as bar:
        mode = "append" if args.append else "overwrite" if args.overwrite else "new"
        paths = record_logs(
            args.out, args.trajectories, args.steps, args.seed, args.layout, bar.update, args.protocol, mode
        )
    what = PROTOCOL_WORDS[args.protocol].format(n=args.trajectories)
    print(f"wrote {what} trajectories of {args.steps} steps ({len(paths)} runs) to {args.out}")
    if args.minari:
        from diva.sources.minari_datasets import export_dataset
        from diva.sources.read import read_trajectories

        dataset = export_dataset(read_trajectories([args.out]), args.minari)
        print(f"wrote the folder's runs as Minari dataset {args.minari} to {dataset}")
    return 0
