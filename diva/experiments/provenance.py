"""Where a measurement was made, kept with its data: the commit, the cores, the CPU model,
the CPU time the run used and the CPU the host stole meanwhile (a virtual machine's
``steal`` in ``/proc/stat``).

    with Provenance() as run:
        ...measure...
    report["provenance"] = run.record()

``diva evaluate`` writes it into ``results.json``; the benchmarks (``benchmarks/``) into
their reports.
"""

from __future__ import annotations

import os
import platform
import resource
import subprocess
import time
from pathlib import Path

from diva import __version__

#: The checkout that holds this package, when it is one (an editable install).
CHECKOUT = Path(__file__).resolve().parents[2]

#: Paths whose changes do not change what a benchmark measures: other benchmarks' reports
#: and the docs generated from them (a run made while another's report awaits its commit
#: ran the committed code).
NOT_CODE = ("benchmarks/results", "docs/_generated")


def _git(cwd: Path, *args: str) -> str:
    """git's output, stripped; raises OSError or CalledProcessError outside git."""
    return subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, check=True).stdout.strip()


def _changed(cwd: Path, *pathspec: str) -> bool:
    """Whether tracked files under ``pathspec`` (git's, relative to ``cwd``) differ from the
    commit; raises OSError or CalledProcessError outside git."""
    return bool(_git(cwd, "status", "--porcelain", "--untracked-files=no", "--", *pathspec))


def commit(root: Path = CHECKOUT) -> str:
    """The checkout's commit, with ``-dirty`` when tracked files other than :data:`NOT_CODE`
    differ from it; "unknown" when ``root`` is not the top of a git work tree (a package
    installed into a virtual environment that lies inside somebody's repository is not that
    repository's code)."""
    root = Path(root).resolve()
    try:
        if Path(_git(root, "rev-parse", "--show-toplevel")).resolve() != root:
            return "unknown"
        head = _git(root, "rev-parse", "--short", "HEAD")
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
    """The CPU's model name from ``/proc/cpuinfo``, else what :mod:`platform` says."""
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
    or ``Provenance.start()`` ... ``record()`` where a block does not fit. ``root``: the
    checkout whose commit is recorded (default: the one holding this package)."""

    def __init__(self, root: Path = CHECKOUT) -> None:
        self.root = Path(root)

    @classmethod
    def start(cls, root: Path = CHECKOUT) -> Provenance:
        return cls(root).__enter__()

    def __enter__(self) -> Provenance:
        self.commit = commit(self.root)  # the code that runs, read before the run writes anything
        self.start_wall, self.start_cpu, self.start_steal = (
            time.perf_counter(),
            cpu_seconds(),
            steal_seconds(),
        )
        return self

    def __exit__(self, *exc) -> None:
        self.end_wall, self.end_cpu, self.end_steal = time.perf_counter(), cpu_seconds(), steal_seconds()

    def record(self) -> dict:
        """commit, diva's version, cores (the machine's) and usable_cores (this process's
        affinity: a container's cpuset may allow fewer), cpu, wall_s, cpu_s, steal_s (None
        where unknown)."""
        if not hasattr(self, "end_wall"):
            self.__exit__()
        steal = None
        if self.start_steal is not None and self.end_steal is not None:
            steal = round(self.end_steal - self.start_steal, 1)
        return {
            "commit": self.commit,
            "version": __version__,
            "cores": os.cpu_count(),
            "usable_cores": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
            "cpu": cpu_model(),
            "wall_s": round(self.end_wall - self.start_wall, 1),
            "cpu_s": round(self.end_cpu - self.start_cpu, 1),
            "steal_s": steal,
        }
