"""The planted bugs of ``tests/planted_bugs.py`` still apply to the code: each one's old
text occurs exactly once in its file (after its own earlier edits), so a mutation run
plants every bug instead of stopping at the first whose code has moved on."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
import planted_bugs  # noqa: E402


@pytest.mark.parametrize("number", range(1, len(planted_bugs.BUGS) + 1))
def test_each_planted_bug_still_finds_its_text_once(number):
    what, path, old, new, _, *more = planted_bugs.BUGS[number - 1]
    text = (ROOT / path).read_text()
    for a, b in [(old, new), *more]:
        assert text.count(a) == 1, f"bug {number} ({what}): {a!r} occurs {text.count(a)} times in {path}"
        text = text.replace(a, b)


@pytest.mark.parametrize("number", range(1, len(planted_bugs.BUGS) + 1))
def test_each_planted_bug_names_test_files_that_exist(number):
    """A test path that does not exist makes pytest exit with 4, which a mutation run would
    read as the bug caught."""
    what, *_, selector = planted_bugs.BUGS[number - 1][:5]
    paths = [token.split("::")[0] for token in selector.split() if token.startswith("tests/")]
    assert paths, f"bug {number} ({what}) names no test file: {selector!r}"
    for path in paths:
        assert (ROOT / path).is_file(), f"bug {number} ({what}): {path} does not exist"


def test_a_bug_whose_text_has_moved_on_is_named(tmp_path):
    """The check above on a bug written by hand against a file that no longer holds its text."""
    (tmp_path / "repo").mkdir()
    (tmp_path / "repo" / "f.py").write_text("x = 2\n")
    bug = ("x is 3", "f.py", "x = 1", "x = 3", "tests")
    with pytest.raises(SystemExit, match=r"'x = 1' occurs 0 times in f.py"):
        planted_bugs.plant(tmp_path / "repo", bug)
