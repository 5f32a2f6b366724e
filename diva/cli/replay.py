"""``diva replay``: a controller run offline over logs, frame by frame, as CSV."""

from __future__ import annotations

import csv
import sys
from pathlib import Path

from diva.cli.common import (
    LOGS_HELP,
    check_output,
    first_line_starts,
    load_logs,
    model_files,
    non_negative,
    path,
    warn_blind,
)


def add_parser(sub, sources) -> None:
    from diva.method.settings import MODES

    p = sub.add_parser(
        "replay", help="run a controller offline over logs, frame by frame (CSV)", parents=[sources]
    )
    p.add_argument("logs", nargs="+", type=path, help=LOGS_HELP)
    p.add_argument("--model", required=True, type=path, help="a model from 'diva train'")
    p.add_argument("--mode", choices=MODES, help="override the model's controller mode")
    p.add_argument("--margin", type=non_negative(float), help="override the model's margin")
    p.add_argument("--out", type=path, help="CSV file (default: standard output)")
    p.set_defaults(func=run)


def run(args) -> int:
    import io

    from diva.fileio import atomic_write
    from diva.method.model import ValueModel

    replay_csv = ("a replay's CSV", first_line_starts("trajectory,t,action,"))
    check_output(args.out, "--out", (*args.logs, *model_files(args.model)), replay_csv)
    model = ValueModel.load(args.model)
    trajs = load_logs(args, args.logs)
    out = io.StringIO() if args.out else sys.stdout  # written whole, atomically, at the end
    agree, heading, seen, blind, rows = _write_rows(csv.writer(out), model, trajs, args)
    if args.out:  # only a complete replay replaces the file: an error or Ctrl-C leaves it as it was
        target = Path(args.out)
        target.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(target, lambda f: f.write(out.getvalue().encode()))
    warn_blind(blind, rows)
    if seen:
        # the ground truth's action says where to turn, never when to wait
        kind = "STOP as AHEAD" if model.controller.actions == "speed" else "STOP as AHEAD, a spin as its turn"
        stop = f"; counting {kind}: {heading}/{seen} ({heading / seen:.2f})"
        print(
            f"policy agrees with the ground truth on {agree}/{seen} visible frames ({agree / seen:.2f})"
            f"{stop if model.controller.actions != 'paper' else ''}",
            file=sys.stderr,
        )
    return 0


def _write_rows(writer, model, trajs, args) -> tuple[int, int, int, int, int]:
    """One CSV row a frame; returns the visible frames on which the policy agrees with the
    ground truth's action, on which it agrees counting STOP as AHEAD and a spin as its
    turn (the heading it takes), their number, the blind decisions (every candidate valued
    the same) and the rows written."""
    from arena.actions import Action, action_set
    from diva.experiments.training import replay
    from diva.method.controller import is_blind

    columns = [f"v_{a.name.lower()}" for a in action_set(model.controller.actions)]
    writer.writerow(["trajectory", "t", "action", *columns, "blind", "gt_action", "visible"])
    agree = heading = seen = blind = rows = 0  # heading: STOP counts as AHEAD (neither turns)
    turn_of = {Action.STOP: Action.AHEAD, Action.SPIN_RIGHT: Action.RIGHT, Action.SPIN_LEFT: Action.LEFT}
    for i, traj in enumerate(trajs):
        actions, values = replay(model, traj, args.mode, args.margin)
        truth = traj.truth or {}
        for t in range(len(traj)):
            gt = int(truth["gt_action"][t]) if "gt_action" in truth else ""
            vis = int(bool(truth["visible"][t])) if "visible" in truth else ""
            no_view = is_blind(values[t])
            blind += no_view
            rows += 1
            writer.writerow([i, t, int(actions[t]), *(f"{v:.6g}" for v in values[t]), int(no_view), gt, vis])
            if gt != "" and vis == 1:
                seen += 1
                agree += int(actions[t]) == gt
                heading += int(turn_of.get(Action(int(actions[t])), actions[t])) == gt
    return agree, heading, seen, blind, rows
