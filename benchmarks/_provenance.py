"""Where a measurement was made, kept with its data: the commit, the cores, the CPU model,
the CPU time the run used and the CPU the host stole meanwhile (a virtual machine's
``steal`` in ``/proc/stat``).

    with Provenance() as run:
        ...measure...
    report["provenance"] = run.record()
"""

from __future__ import annotations

import os
import platform
import resource
import subprocess
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


#: Paths whose changes do not change what a benchmark measures: other benchmarks' reports
#: and the docs generated from them (a run made while another's report awaits its commit
#: ran the committed code).
NOT_CODE = ("benchmarks/results", "docs/_generated")


def _changed(cwd: Path, *pathspec: str) -> bool:
    """Whether tracked files under ``pathspec`` (git's, relative to ``cwd``) differ from the
    commit; raises OSError or CalledProcessError outside git."""
    return bool(
        subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "--", *pathspec],
            cwd=cwd,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    )


def commit(root: Path = ROOT) -> str:
    """The checkout's commit, with ``-dirty`` when tracked files other than :data:`NOT_CODE`
    differ from it; "unknown" outside git."""
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = _changed(root, ".", *(f":!{path}" for path in NOT_CODE))
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("-dirty" if dirty else "")


def uncommitted(path: Path) -> bool:
    """Whether ``path`` (a tracked file) differs from its committed copy: a report a run reads
    as input (``docking.py --no-sb3`` keeps the SB3 rows of the file it replaces) is not
    covered by :func:`commit`'s ``-dirty``, which ignores :data:`NOT_CODE`. False outside git."""
    path = Path(path).resolve()
    try:
        return _changed(path.parent, path.name)
    except (OSError, subprocess.CalledProcessError):
        return False


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def steal_seconds() -> float | None:
    """The CPU time stolen by the host since boot (s), all cores; None where unknown."""
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def cpu_seconds() -> float:
    """CPU time of this process and its finished children (s)."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


class Provenance:
    """Measures a run's wall and CPU time and the host's steal over it: a context manager,
    or ``Provenance.start()`` ... ``record()`` where a block does not fit."""

    @classmethod
    def start(cls) -> Provenance:
        return cls().__enter__()

    def __enter__(self) -> Provenance:
        self.commit = commit()  # the code that runs, read before the run writes anything
        self.start_wall, self.start_cpu, self.start_steal = (
            time.perf_counter(),
            cpu_seconds(),
            steal_seconds(),
        )
        return self

    def __exit__(self, *exc) -> None:
        self.end_wall, self.end_cpu, self.end_steal = time.perf_counter(), cpu_seconds(), steal_seconds()

    def record(self) -> dict:
        """commit, cores, cpu, wall_s, cpu_s, steal_s (None where unknown)."""
        if not hasattr(self, "end_wall"):
            self.__exit__()
        steal = None
        if self.start_steal is not None and self.end_steal is not None:
            steal = round(self.end_steal - self.start_steal, 1)
        return {
            "commit": self.commit,
            "cores": os.cpu_count(),
            "cpu": cpu_model(),
            "wall_s": round(self.end_wall - self.start_wall, 1),
            "cpu_s": round(self.end_cpu - self.start_cpu, 1),
            "steal_s": steal,
        }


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
