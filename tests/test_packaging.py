"""The distribution: its name, one version everywhere, typed packages, the license."""

from __future__ import annotations

import importlib
import importlib.metadata
from pathlib import Path
from xml.etree import ElementTree

import pytest

DISTRIBUTION = "diva-rl"  # "diva" and "arena" are other projects on PyPI
PACKAGES = ("diva", "arena", "diva_gym")


def test_one_version_for_the_distribution_and_its_packages():
    version = importlib.metadata.version(DISTRIBUTION)
    for name in PACKAGES:
        assert importlib.import_module(name).__version__ == version, name
    # the ROS package that starts the nodes from roslaunch, and its license
    package = ElementTree.parse(Path(__file__).parents[1] / "ros" / "diva_ros" / "package.xml").getroot()
    assert package.findtext("version") == version and package.findtext("license") == "MIT"


@pytest.mark.parametrize("name", PACKAGES)
def test_packages_are_marked_typed(name):
    assert (Path(importlib.import_module(name).__file__).parent / "py.typed").is_file()


def test_metadata_declares_the_license_and_the_command():
    meta = importlib.metadata.metadata(DISTRIBUTION)
    assert meta["License-Expression"] == "MIT"
    assert "Typing :: Typed" in meta.get_all("Classifier")
    scripts = {e.name: e.value for e in importlib.metadata.entry_points(group="console_scripts")}
    assert scripts.get("diva") == "diva.cli:main"
    root = Path(__file__).resolve().parents[1]
    assert "MIT License" in (root / "LICENSE").read_text()
