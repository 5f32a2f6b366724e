"""What the benchmarks share: where a measurement was made (:mod:`diva.experiments.provenance`:
the commit, the cores, the CPU model, the CPU time the run used and the CPU the host stole
meanwhile), where their reports go, and how a report is written.

    with Provenance() as run:
        ...measure...
    report["provenance"] = run.record()
"""

from __future__ import annotations

from pathlib import Path

from diva.experiments.provenance import Provenance, commit, cpu_seconds, uncommitted  # noqa: F401

ROOT = Path(__file__).resolve().parents[1]

RESULTS = ROOT / "benchmarks" / "results"


def add_out_argument(parser, name: str) -> None:
    """``--out``: where the report goes (default: the committed ``results/NAME.json``)."""
    parser.add_argument(
        "--out", type=Path, default=RESULTS / f"{name}.json", help=f"report (default: results/{name}.json)"
    )


def speed_row(what: str, figure: float, baseline: float, unit: str, baseline_name: str) -> dict:
    """One measured figure beside its baseline of the same run, and their ratio."""
    return {
        "what": what,
        "figure": f"{figure:,.0f} {unit}" if figure >= 100 else f"{figure:.3g} {unit}",
        "baseline": f"{baseline_name}: {baseline:,.0f} {unit}"
        if baseline >= 100
        else f"{baseline_name}: {baseline:.3g} {unit}",
        "ratio": figure / baseline,
        "value": figure,
        "baseline_value": baseline,
    }


def write_report(path: Path, data: dict, run: Provenance) -> Path:
    """``data`` with the run's provenance, written atomically as JSON."""
    from diva.fileio import write_json

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json(path, {**data, "provenance": run.record()})
    return path
