"""Sphinx configuration of the diva documentation (furo theme, MyST Markdown, autodoc).

Build: ``sphinx-build -W docs docs/_build`` (warnings are errors). The results tables and
the environments' specifications are generated from the committed results files and the
envs' docstrings before each build (``docs/generate.py``), so no number is typed by hand.
"""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # generate.py
sys.path.insert(0, str(HERE.parent))  # the packages, when not installed

import generate  # noqa: E402

import diva  # noqa: E402

generate.write_all(HERE / "_generated")

project = "diva"
author = "The diva developers"
release = version = diva.__version__
copyright = "the diva developers, MIT License"  # noqa: A001 (Sphinx's name)

extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinx.ext.viewcode"]
source_suffix = {".md": "markdown"}
exclude_patterns = ["_build", "_generated/*.md", "README.md"]
myst_enable_extensions = ["colon_fence", "deflist"]
myst_heading_anchors = 3
html_theme = "furo"
html_title = f"diva {release}"
html_static_path = []
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {}
napoleon_numpy_docstring = True
suppress_warnings = ["myst.xref_missing"]
nitpicky = False

# The envs' docstrings are Gymnasium-style Markdown (sections, tables), rendered on the
# Environments page from the same text; in the API reference each env shows its signature
# and points there.
ENV_SPECS = {
    "diva_gym.follow_env.DiVAFollowEnv": "DiVAFollow-v0",
    "diva_gym.dock_env.DiVADockEnv": "DiVADock-v0",
}


def _env_docstring(app, what, name, obj, options, lines):
    if what == "class" and name in ENV_SPECS:
        env_id = ENV_SPECS[name]
        anchor = env_id.lower()
        lines[:] = [
            f'The ``{env_id}`` environment: ``gymnasium.make("{env_id}", ...)`` after ``import diva_gym``.',
            "",
            "Its specification (action and observation spaces, rewards, starting state, episode end,",
            f"arguments) is on the :doc:`environments` page, `{env_id} <environments.html#{anchor}>`_.",
        ]


# Docstrings with Gymnasium's "## Section" headings and fenced code, shown in the API
# reference as reST: a heading becomes a rubric, a fence a code block.
MARKDOWN_DOCSTRINGS = {
    "diva_gym.vector_env.ArenaVectorEnv",
    "diva_gym.vector_env.DiVAFollowVectorEnv",
    "diva_gym.vector_env.DiVADockVectorEnv",
}


def _markdown_docstring(app, what, name, obj, options, lines):
    if what != "class" or name not in MARKDOWN_DOCSTRINGS:
        return
    out, in_code = [], False
    for line in lines:
        if line.startswith("```"):
            out += [".. code-block:: python", ""] if not in_code else [""]
            in_code = not in_code
        elif in_code:
            out.append("   " + line)
        elif line.startswith("## "):
            out += [f".. rubric:: {line[3:]}", ""]
        else:
            out.append(line)
    lines[:] = out


def setup(app):
    app.connect("autodoc-process-docstring", _env_docstring)
    app.connect("autodoc-process-docstring", _markdown_docstring)
