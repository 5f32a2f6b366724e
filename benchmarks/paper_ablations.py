"""Why REG-DiVA and NOISY-DiVA match DiVA here: regularisation and lesion strength.

On the 11 x 128 go-ahead logs (recorded, or given with --logs), offline and
leave-one-trajectory-out: held-out Kendall tau of V against -t and the forward
controller's accuracy against the ground truth on visible frames,

* for RankSVM across C and for ridge regression across alpha;
* for NOISY-DiVA with 10, 40 and 80 irrelevant frames before each trajectory;

and the cosine similarity of the learned weights to DiVA's.

    python benchmarks/paper_ablations.py [--logs diva-demo/logs]
"""

from __future__ import annotations

import argparse
import tempfile

import numpy as np

from diva.experiments.recording import irrelevant_views, protocol_of, record_logs
from diva.experiments.training import add_noise, leave_one_out, train
from diva.method.features import KeypointGrid
from diva.sources.read import read_trajectories


def _row(label: str, res: dict, cos: float | None = None) -> str:
    acc = np.mean([a for a in res["accuracy"]["forward"] if a is not None])
    extra = "" if cos is None else f"  cos(w, w_DiVA) {cos:5.2f}"
    return f"{label:<34} tau {np.mean(res['tau']):5.2f}  accuracy {acc:5.2f}{extra}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--logs", help="go-ahead logs (default: record 11 x 128 in a temporary folder)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        if args.logs is None:
            record_logs(tmp, 11, 128, seed=0)
        # the paper's protocol: the go-ahead runs of a recording that holds speed-mismatch runs too
        trajs = [t for t in read_trajectories([args.logs or tmp]) if protocol_of(t) == "go_ahead"]
    features = KeypointGrid()
    diva = train(trajs, "diva", features)
    w = diva.model.weights

    def cos(v):
        return float(v @ w / np.linalg.norm(v) / np.linalg.norm(w))

    print(f"{len(trajs)} go-ahead trajectories; DiVA's C chosen by leave-one-out tau: {diva.value:g}")
    for C in (1e-6, 1e-5, 1e-4, 1e-3):
        print(_row(f"RankSVM C={C:g}", leave_one_out(trajs, "diva", C, features, modes=("forward",))))
    for alpha in (1e2, 1e4, 1e6):
        model = train(trajs, "reg", features, value=alpha).model
        print(
            _row(
                f"ridge alpha={alpha:g}",
                leave_one_out(trajs, "reg", alpha, features, modes=("forward",)),
                cos(model.weights),
            )
        )
    for k in (10, 40, 80):
        noisy = add_noise(trajs, irrelevant_views(k * len(trajs), seed=777))
        t = train(noisy, "diva", features)
        res = leave_one_out(noisy, "diva", t.value, features, modes=("forward",), eval_trajectories=trajs)
        print(_row(f"NOISY-DiVA, {k} frames/traj (C={t.value:g})", res, cos(t.model.weights)))


if __name__ == "__main__":
    main()
