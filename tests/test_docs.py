"""Every Python and shell block of the README and of the documentation runs, page by page.

Each page's blocks run in order in a fresh folder: the Python blocks in one namespace, the
shell blocks with ``bash -e``. A marker after a block, an HTML comment that the rendered
page does not show, says what the test changes::

    <!-- test: replace("--episodes 100", "--episodes 2") -->   run with fewer episodes
    <!-- test: setup("diva -q record --out logs") -->             a shell command first
    <!-- test: skip(why) -->                                       not run, and why
    <!-- test: ros -->                                             with a roscore of its own
"""

from __future__ import annotations

import ast
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^```(\w+)[^\n]*\n(.*?)^```\s*$", re.M | re.S)
MARKER = re.compile(r"\A\s*<!-- test: (.*?) -->")
DIRECTIVE = re.compile(r"(\w+)(?:\((.*?)\))?(?=\s|$)")
RUN = ("python", "bash")


@dataclass
class Block:
    page: Path
    line: int
    language: str
    code: str
    replace: list[tuple[str, str]] = field(default_factory=list)
    setup: list[str] = field(default_factory=list)
    skip: str | None = None
    ros: bool = False

    def source(self) -> str:
        code = self.code
        for old, new in self.replace:
            if old not in code:
                raise AssertionError(
                    f"{self.where}: the marker replaces {old!r}, which the block does not hold"
                )
            code = code.replace(old, new)
        return code

    @property
    def where(self) -> str:
        page = self.page.relative_to(ROOT) if self.page.is_relative_to(ROOT) else self.page
        return f"{page}:{self.line}"


def blocks_of(page: Path) -> list[Block]:
    """The page's Python and shell blocks, each with the marker that follows it."""
    text = page.read_text()
    out = []
    for m in FENCE.finditer(text):
        if m.group(1) not in RUN:
            continue
        block = Block(page, text.count("\n", 0, m.start()) + 1, m.group(1), m.group(2))
        marker = MARKER.match(text[m.end() :])
        if marker:
            _apply(block, marker.group(1))
        out.append(block)
    return out


def _apply(block: Block, text: str) -> None:
    for name, args in DIRECTIVE.findall(text):
        values = ast.literal_eval(f"({args},)") if args and name != "skip" else ()
        if name == "replace":
            block.replace.append((values[0], values[1]))
        elif name == "setup":
            block.setup.append(values[0])
        elif name == "skip":
            block.skip = args or "skipped"
        elif name == "ros":
            block.ros = True
        else:
            raise AssertionError(f"{block.where}: unknown test marker {name!r}")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class PageRunner:
    """Runs a page's blocks in ``folder``: Python in one namespace, shell with bash -e."""

    def __init__(self, folder: Path) -> None:
        self.folder, self.namespace, self.core = folder, {"__name__": "__main__"}, None
        self.env = {**os.environ, "MINARI_DATASETS_PATH": str(folder / "minari"), "MPLBACKEND": "Agg"}
        self.env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{self.env['PATH']}"

    def run(self, block: Block) -> None:
        for command in block.setup:
            self._bash(command, block)
        if block.ros:
            self._roscore()
        if block.language == "bash":
            self._bash(block.source(), block)
            return
        previous = Path.cwd()
        os.chdir(self.folder)
        try:
            exec(compile(block.source(), block.where, "exec"), self.namespace)  # noqa: S102 (the page's own code)
        finally:
            os.chdir(previous)

    def _bash(self, code: str, block: Block) -> None:
        done = subprocess.run(
            ["bash", "-e", "-o", "pipefail", "-c", code], cwd=self.folder, env=self.env,
            capture_output=True, text=True, timeout=900, start_new_session=True,
        )  # fmt: skip
        if done.returncode != 0:
            raise AssertionError(
                f"{block.where}: exit {done.returncode}\n{done.stdout[-1500:]}\n{done.stderr[-1500:]}"
            )

    def _roscore(self) -> None:
        if shutil.which("roscore") is None:
            pytest.skip("ROS 1 is not installed (apt-get install ros-core python3-rospy ...)")
        if self.core is not None:
            return
        port = _free_port()
        self.env.update(
            ROS_MASTER_URI=f"http://127.0.0.1:{port}", ROS_IP="127.0.0.1", ROS_HOME=str(self.folder / "ros")
        )
        self.core = subprocess.Popen(
            ["roscore", "-p", str(port)], env=self.env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            start_new_session=True,
        )  # fmt: skip
        import rosgraph

        deadline = time.monotonic() + 30
        while not rosgraph.is_master_online(master_uri=self.env["ROS_MASTER_URI"]):
            assert time.monotonic() < deadline, "roscore did not start"
            time.sleep(0.2)

    def close(self) -> None:
        if self.core is not None:
            os.killpg(self.core.pid, signal.SIGINT)
            self.core.wait(timeout=20)


def run_page(page: Path, folder: Path) -> int:
    """Run every block of ``page`` that is not skipped; returns how many ran."""
    runner = PageRunner(folder)
    ran = 0
    try:
        for block in blocks_of(page):
            if block.skip is None:
                runner.run(block)
                ran += 1
    finally:
        runner.close()
    return ran


@pytest.mark.parametrize("page", PAGES, ids=[p.name for p in PAGES])
def test_every_block_of_the_page_runs(page, tmp_path):
    blocks = blocks_of(page)
    assert all(b.skip is None or b.skip.strip() for b in blocks)
    run_page(page, tmp_path)


def test_the_readme_and_the_site_hold_blocks_that_run():
    counts = {p.name: sum(b.skip is None for b in blocks_of(p)) for p in PAGES}
    least = {"README.md": 4, "getting-started.md": 4, "method.md": 3, "robot.md": 3, "environments.md": 1}
    assert all(counts[name] >= n for name, n in least.items()), counts


def test_a_planted_typo_in_a_block_fails(tmp_path):
    page = tmp_path / "page.md"
    good = "```python\nimport gymnasium as gym\n\nenv = gym.make('CartPole-v1')\n```\n"
    page.write_text(good + "\n```bash\ndiva --version\n```\n")
    assert run_page(page, tmp_path) == 2
    for typo in (good.replace("gym.make", "gym.mkae"), "```bash\ndiva --verison\n```\n"):
        page.write_text(typo)
        with pytest.raises((AssertionError, AttributeError)):
            run_page(page, tmp_path)


def test_markers_shrink_skip_and_say_what_they_miss(tmp_path):
    page = tmp_path / "page.md"
    page.write_text(
        '```bash\ntest "$(echo 100)" = 2\n```\n\n<!-- test: replace("echo 100", "echo 2") -->\n\n'
        "```bash\nexit 1\n```\n<!-- test: skip(needs a robot) -->\n"
    )
    (shrunk, skipped) = blocks_of(page)
    assert shrunk.replace == [("echo 100", "echo 2")] and skipped.skip == "needs a robot"
    assert run_page(page, tmp_path) == 1
    page.write_text('```bash\ntrue\n```\n<!-- test: replace("not there", "x") -->\n')
    with pytest.raises(AssertionError, match="which the block does not hold"):
        run_page(page, tmp_path)


def _generate_module():
    """docs/generate.py, imported from its folder (which is not a package)."""
    sys.path.insert(0, str(ROOT / "docs"))
    try:
        import generate
    finally:
        sys.path.remove(str(ROOT / "docs"))
    return generate


def test_the_readme_table_is_the_one_generated_from_the_results():
    generate = _generate_module()
    assert generate.follow_table() in (ROOT / "README.md").read_text()


def test_the_train_speed_note_reads_both_formats_of_its_results_file():
    generate = _generate_module()
    assert generate._whole_command({"whole_command_1x_s": 20.56}) == "20.6 s wall"  # before 351d439
    runs = {"whole_command_1x": {"wall_s": 8.5, "wall_s_all": [9.2, 7.9, 8.5], "cpu_s": 10.04}}
    assert generate._whole_command(runs) == "8.5 s wall, the median of 3 runs (7.9 to 9.2 s), 10.0 s of CPU"


def test_the_readme_is_a_newcomers_page():
    text = (ROOT / "README.md").read_text()
    headings = [line for line in text.splitlines() if line.startswith("## ")]
    assert len(text.encode()) <= 12_000
    assert headings[:5] == [
        "## Install",
        "## Quickstart",
        "## Gymnasium",
        "## Stable-Baselines3",
        "## On your robot",
    ]


def test_the_failure_modes_table_of_a_set_that_never_disagreed(tmp_path, monkeypatch):
    """No disagreement and no Oracle turn: the row says so instead of failing the build."""
    generate = _generate_module()
    quiet = {
        "follow_steps_mean": 300.0,
        "bands": {
            "near": {"steps": 0, "agree": None},
            "mid": {"steps": 4, "agree": 1.0, "value_gap_median": 0.0123},
        },  # no far band: its gap is "-" too
        "top_disagreements": [],
        "turns_answered_without_turning": {
            "LEFT": {"steps": 0, "share": None},
            "RIGHT": {"steps": 2, "share": 0.5},
        },
        "lost": {"episodes": 0, "near": 0, "mid": 0, "far": 0, "never_seen": 0},
    }
    report = {
        "sets": {"paper": quiet},
        "shipped": "paper",
        "episodes": 1,
        "seed": 10000,
        "max_steps": 300,
        "bands_m": {"near": [0.0, 0.45], "mid": [0.45, 1.0], "far": [1.0, None]},
        "decision_map": {"poses": 2},
    }
    (tmp_path / "failure_modes.json").write_text(json.dumps(report))
    monkeypatch.setattr(generate, "BENCH", tmp_path)
    row = generate.failure_modes_table().splitlines()[2]
    assert row == (
        "| **paper** (shipped) | 300.0 | mid 100 % | none | - / 50 % | - / 0.0123 / - "
        "| 0: near 0, mid 0, far 0 |"
    )


def test_the_contact_table_by_hand(tmp_path, monkeypatch):
    generate = _generate_module()
    report = {
        "episodes": 2,
        "seed": 10000,
        "settings": {"threshold": 120},
        "oracle": {"follow_mean": 200.0},
        "rows": [
            {
                "handover_m": 0.0,
                "decider": "Oracle",
                "follow_mean": 100.0,
                "share": 0.5,
                "share_ci": [0.4, 0.6],
            },
            {
                "handover_m": 0.35,
                "decider": "AHEAD",
                "follow_mean": 90.0,
                "share": 0.45,
                "share_ci": [0.3, 0.5],
            },
        ],
        "near": {
            "handover_m": 0.35,
            "frames": 4,
            "agree": 0.25,
            "always_ahead_agrees": 0.75,
            "agree_by_oracle_action": {"AHEAD": 1 / 3, "RIGHT": None, "LEFT": 0.0},
            "distance_m": {"median": 0.13, "quartiles": [0.12, 0.16]},
        },
    }
    (tmp_path / "contact.json").write_text(json.dumps(report))
    monkeypatch.setattr(generate, "BENCH", tmp_path)
    lines = generate.contact_table().splitlines()
    assert lines[2:5] == [
        "| the model alone | 100.0 | 50 % (40–60) |",
        "| AHEAD below 0.35 m | 90.0 | 45 % (30–50) |",
        "| the Oracle alone | 200.0 | 100 % |",
    ]
    assert (
        "the model agrees with it on 25 % (AHEAD 33 %, LEFT 0 %), where always AHEAD would on 75 %"
        in lines[6]
    )
