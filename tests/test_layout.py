"""The house: imports run one way between rooms, and every function reads at once.

The rooms, from the bottom: ``arena`` <- ``diva_gym`` <- ``diva`` (its face, ``errors``,
``fileio``) <- ``diva.method`` <- ``diva.sources``, ``diva.rl`` <- ``diva.robot`` <-
``diva.experiments`` <- ``diva.cli`` <- ``benchmarks``. A module may import from its own
room and from rooms below it, never from a room above or beside it. Imports inside
functions count as much as those at the top.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("arena", "diva", "diva_gym", "benchmarks")
MAX_FUNCTION_LINES = 60
# (room, floor): a room imports only from its own room and from lower floors
ROOMS = (
    ("arena", 0),
    ("diva_gym", 1),
    ("diva", 2),  # the package's face, diva.errors, diva.fileio
    ("diva.method", 3),
    ("diva.sources", 4),
    ("diva.rl", 4),
    ("diva.robot", 5),
    ("diva.experiments", 6),
    ("diva.cli", 7),
    ("diva.__main__", 8),
    ("benchmarks", 8),
)


def _modules() -> dict[str, Path]:
    out = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


def room_of(module: str) -> tuple[str, int] | None:
    """The room of a module of the project (the longest matching room), or None."""
    best = None
    for room, floor in ROOMS:
        if (module == room or module.startswith(room + ".")) and (best is None or len(room) > len(best[0])):
            best = (room, floor)
    return best


def imports_of(path: Path, module: str) -> list[tuple[str, int]]:
    """The project modules imported by a file, and the line of each import."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: from the file's package
                base = ".".join(
                    package.split(".")[: len(package.split(".")) - node.level + 1] + [base]
                ).strip(".")
            out.append((base, node.lineno))
            out += [(f"{base}.{alias.name}", node.lineno) for alias in node.names]
    modules = _modules()
    return [(name, line) for name, line in out if name in modules]


def back_arrows(modules: dict[str, Path]) -> list[str]:
    """Every import from a room above, or from another room of the same floor."""
    bad = []
    for module, path in modules.items():
        here = room_of(module)
        if here is None:
            continue
        for target, line in imports_of(path, module):
            there = room_of(target)
            if there is None or there[0] == here[0]:
                continue
            if there[1] >= here[1]:
                bad.append(
                    f"{path.relative_to(ROOT)}:{line}: {module} ({here[0]}) imports {target} ({there[0]})"
                )
    return bad


def test_every_module_has_a_room():
    assert [m for m in _modules() if room_of(m) is None] == []


def test_imports_run_one_way_between_rooms():
    assert back_arrows(_modules()) == []


def test_no_import_circles_between_modules():
    modules = _modules()
    graph = {m: {t for t, _ in imports_of(p, m) if t != m} for m, p in modules.items()}
    # a package's face may import its own modules (it lists what it holds); they must not import it
    state: dict[str, int] = {}
    circles = []

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                circles.append(" -> ".join(stack[stack.index(nxt) :] + [nxt]))
            elif nxt not in state:
                visit(nxt, [*stack, nxt])
        state[node] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    assert circles == []


def test_the_checks_see_a_planted_back_arrow_and_circle(tmp_path, monkeypatch):
    """A method module that imports a source is an arrow that runs back up."""
    method = tmp_path / "diva" / "method"
    method.mkdir(parents=True)
    (tmp_path / "diva" / "sources").mkdir()
    (method / "bad.py").write_text("from diva.sources.good import x\n")
    (tmp_path / "diva" / "sources" / "good.py").write_text("from diva.method.bad import y\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    bad = back_arrows(_modules())
    assert len(bad) == 1 and "diva.method.bad (diva.method) imports diva.sources.good" in bad[0]
    with pytest.raises(AssertionError):
        test_no_import_circles_between_modules()


def long_functions() -> list[tuple[int, str]]:
    rows = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    lines = node.end_lineno - node.lineno + 1
                    if lines > MAX_FUNCTION_LINES:
                        rows.append((lines, f"{path.relative_to(ROOT)}:{node.lineno} {node.name}"))
    return sorted(rows, reverse=True)


def test_every_function_reads_at_once():
    assert long_functions() == []


def test_the_length_count_sees_a_planted_long_function(tmp_path, monkeypatch):
    (tmp_path / "arena").mkdir()
    body = "".join(f"    x{i} = {i}\n" for i in range(MAX_FUNCTION_LINES))
    (tmp_path / "arena" / "long.py").write_text(f"def long():\n{body}")  # 61 lines
    (tmp_path / "arena" / "short.py").write_text("def short():\n" + body[: -len("    x59 = 59\n")])
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    assert long_functions() == [(61, "arena/long.py:1 long")]


def test_the_design_notes_draw_these_rooms_in_this_order():
    """docs/design.md opens with the layout: every room, each above the rooms it imports."""
    text = (ROOT / "docs" / "design.md").read_text()
    picture = text.split("## The layout", 1)[1].split("```", 2)[1]
    names = [line.split()[0].rstrip("/") for line in picture.splitlines() if line[:1].isalpha()]
    floors = dict(ROOMS)
    assert set(names) == set(floors) - {"diva.__main__"}
    assert [floors[n] for n in names] == sorted((floors[n] for n in names), reverse=True)
