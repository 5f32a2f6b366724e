"""`diva train`'s time against the frames recorded: 1x, 2x, 4x, 8x the default recording.

The default recording is `diva record`'s: 11 runs of each naive protocol, 128 frames
each (2,816 frames). Each scale records the same 22 runs k times longer (a user's robot
logs are longer than the paper's) and times, in this process and in the same run:

- reading the log folder (PNG decoding) and the shipped pipeline
  (:func:`diva.method.pipeline.train_pipeline`: the selection over the whole grid and
  the final fit), with the thresholds scored in one process per core as ``diva train``
  scores them, median wall and CPU seconds over repeats;
- at 1x, the same training with the thresholds scored in this one process, as a ratio;
- the growth: each scale's training time against the 1x one, and the exponent b of
  time ~ frames^b fitted on all scales;
- at 1x, the features of the grid's nine thresholds from one FAST detection (the
  selection's keypoint table) against the detector run at every threshold (the way
  before), as a ratio;
- at 1x, the whole command in a fresh process (``python -m diva train``: imports too),
  5 times (once with --quick): the median wall seconds, every run's, the median CPU seconds.

    python benchmarks/train_speed.py            # 1x .. 8x, 3 repeats (about 7 min here)
    python benchmarks/train_speed.py --quick    # a smoke run (CI)
"""

from __future__ import annotations

import argparse
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _provenance import RESULTS, Provenance, cpu_seconds, speed_row, write_report  # noqa: E402

from diva.cli.common import usable_cores  # noqa: E402
from diva.experiments.recording import record_logs  # noqa: E402
from diva.method.features import KeypointGrid, KeypointTable  # noqa: E402
from diva.method.pipeline import TrainingRequest, train_pipeline  # noqa: E402
from diva.method.selection import SelectionGrid  # noqa: E402
from diva.sources.read import read_trajectories  # noqa: E402

DEFAULT_STEPS = 128  # diva record's frames per run
WORKERS = usable_cores()  # diva train's default: one process per core it may use


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--quick",
        action="store_true",
        help="3 runs of each protocol, 8 and 16 frames, 1 repeat, threshold and C given",
    )
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", help="report (default: results/train_speed.json; --quick: runs/...)")
    args = parser.parse_args()
    out = Path(
        args.out or (Path("runs") / "train_speed_quick.json" if args.quick else RESULTS / "train_speed.json")
    )
    runs, scales, repeats = (3, (1, 2), 1) if args.quick else (11, (1, 2, 4, 8), args.repeats)
    base_steps = 8 if args.quick else DEFAULT_STEPS
    with Provenance() as run, tempfile.TemporaryDirectory() as tmp:
        # a quick run fixes the threshold and C: a smoke run of every step, not of the grid
        given = ("--threshold", "120", "--C", "1e-5") if args.quick else ()
        request = TrainingRequest(threshold=120, C=1e-5) if args.quick else TrainingRequest()
        rows = [measure_scale(Path(tmp), runs, base_steps * k, repeats, request) for k in scales]
        one_process = measure_scale(Path(tmp), runs, base_steps, repeats, request, workers=1)
        features = feature_sharing(Path(tmp) / f"steps_{base_steps}", repeats)
        command_repeats = 1 if args.quick else max(repeats, 5)
        folder = Path(tmp) / f"steps_{base_steps}"
        command = whole_command(folder, Path(tmp) / "cli.npz", given, command_repeats)
    report = summarise(rows, scales, features, command, repeats)
    report["one_process_1x"] = one_process
    report["speed"].append(
        speed_row(
            f"train on 1x, thresholds scored in {WORKERS} processes",
            rows[0]["train_s"],
            one_process["train_s"],
            "s",
            "in one process",
        )
    )
    print_report(report)
    write_report(out, report, run)
    print(f"wrote {out}")


def measure_scale(
    tmp: Path, runs: int, steps: int, repeats: int, request: TrainingRequest, workers: int | None = None
) -> dict:
    """Record 2 x ``runs`` runs of ``steps`` frames (once), then time reading them and
    training on them with the thresholds scored in ``workers`` processes (default: as
    ``diva train``, one per core)."""
    workers = WORKERS if workers is None else workers
    folder = tmp / f"steps_{steps}"
    if not folder.exists():
        record_logs(folder, runs, steps, seed=0, protocol="both")
    read_s, train_s, train_cpu = [], [], []
    settings = None
    for _ in range(repeats):
        start = time.perf_counter()
        trajectories = read_trajectories([folder])
        read_s.append(time.perf_counter() - start)
        start, cpu = time.perf_counter(), cpu_seconds()
        trained = train_pipeline(trajectories, request, workers=workers)
        train_s.append(time.perf_counter() - start)
        train_cpu.append(cpu_seconds() - cpu)
        settings = trained.settings.describe()
    frames = sum(len(t) for t in trajectories)
    read, train = statistics.median(read_s), statistics.median(train_s)
    print(f"{frames:6d} frames: read {read:.2f} s, train {train:.2f} s", flush=True)
    return {
        "frames": frames,
        "runs": len(trajectories),
        "frames_per_run": steps,
        "read_s": statistics.median(read_s),
        "train_s": statistics.median(train_s),
        "train_cpu_s": statistics.median(train_cpu),
        "train_s_all": train_s,
        "settings": settings,
        "workers": workers,
    }


def feature_sharing(folder: Path, repeats: int) -> dict:
    """The grid's features from one detection against a detection per threshold (median s)."""
    frames = [t.frames for t in read_trajectories([folder])]
    thresholds = SelectionGrid().thresholds
    shared, each = [], []
    for _ in range(repeats):
        start = time.perf_counter()
        table = KeypointTable(frames, 4, min(thresholds))
        counts = [table.counts(t) for t in thresholds]
        shared.append(time.perf_counter() - start)
        start = time.perf_counter()
        dense = [
            np.concatenate([KeypointGrid("fast", 4, t).transform(f) for f in frames]) for t in thresholds
        ]
        each.append(time.perf_counter() - start)
    assert all(np.array_equal(c.toarray(), d) for c, d in zip(counts, dense, strict=True))  # the same counts
    return {"shared_s": statistics.median(shared), "per_threshold_s": statistics.median(each)}


def whole_command(folder: Path, model: Path, given: tuple[str, ...], repeats: int) -> dict:
    """``python -m diva -q train FOLDER --out MODEL`` in a fresh process, ``repeats`` times:
    the median wall seconds, every run's, and the median CPU seconds (user + system)."""
    command = [sys.executable, "-m", "diva", "-q", "train", str(folder), "--out", str(model), *given]
    walls, cpus = [], []
    for _ in range(repeats):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        subprocess.run(command, check=True, capture_output=True)
        walls.append(time.perf_counter() - start)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpus.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
    return {"wall_s": statistics.median(walls), "wall_s_all": walls, "cpu_s": statistics.median(cpus)}


def summarise(rows: list[dict], scales: tuple[int, ...], features: dict, command: dict, repeats: int) -> dict:
    base = rows[0]["train_s"]
    growth = float(
        np.polyfit(np.log([r["frames"] for r in rows]), np.log([r["train_s"] for r in rows]), 1)[0]
    )
    speed = [
        speed_row(f"train on {k}x the frames ({r['frames']})", r["train_s"], base, "s", "1x")
        for k, r in zip(scales, rows, strict=True)
    ]
    speed.append(
        speed_row(
            "the grid's nine thresholds' features from one FAST detection",
            features["shared_s"],
            features["per_threshold_s"],
            "s",
            "a detection per threshold",
        )
    )
    return {
        "repeats": repeats,
        "scales": list(scales),
        "rows": rows,
        "growth_exponent": growth,
        "features": features,
        "whole_command_1x": command,
        "speed": speed,
    }


def print_report(report: dict) -> None:
    print(f"medians over {report['repeats']} repeats")
    for k, row in zip(report["scales"], report["rows"], strict=True):
        ratio = row["train_s"] / report["rows"][0]["train_s"]
        print(
            f"{k}x: {row['frames']:6d} frames, read {row['read_s']:.2f} s, train {row['train_s']:.2f} s "
            f"(CPU {row['train_cpu_s']:.1f} s), {ratio:.2f}x the 1x time; {row['settings']}"
        )
    print(f"growth: train time ~ frames^{report['growth_exponent']:.2f}")
    if "one_process_1x" in report:
        one = report["one_process_1x"]["train_s"]
        print(
            f"1x with the thresholds in one process: {one:.2f} s; in {WORKERS}: "
            f"{report['rows'][0]['train_s']:.2f} s ({one / report['rows'][0]['train_s']:.2f}x)"
        )
    f = report["features"]
    print(
        f"features of the nine thresholds: one detection {f['shared_s']:.2f} s against a detection per "
        f"threshold {f['per_threshold_s']:.2f} s ({f['per_threshold_s'] / f['shared_s']:.1f}x)"
    )
    c = report["whole_command_1x"]
    print(
        f"the whole command at 1x in a fresh process (imports too): {c['wall_s']:.1f} s wall, the median of "
        f"{len(c['wall_s_all'])} ({min(c['wall_s_all']):.1f} to {max(c['wall_s_all']):.1f} s); "
        f"{c['cpu_s']:.1f} s of CPU"
    )


if __name__ == "__main__":
    main()
