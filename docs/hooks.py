"""mkdocs hooks: the command-line reference from the parser, the tutorial from notebooks/.

``cli.md`` is written from ``stepstone ... --help`` at every build, so it cannot drift
from the code; the tutorial notebook is copied in so that mkdocs-jupyter executes it;
the README's links into ``docs/`` (figures) are made relative to the site in the page
that includes it.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import shutil
from pathlib import Path

DOCS = Path(__file__).resolve().parent


def _commands(parser: argparse.ArgumentParser, prefix: str = "") -> list[str]:
    """Every command of the parser, subcommands after their parent ("gait verify")."""
    commands = [prefix]
    for action in parser._actions:  # argparse exposes its subparsers no other way
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                commands += _commands(sub, f"{prefix} {name}".strip())
    return commands


def _help(command: str) -> str:
    from agents.cli import build_parser

    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.suppress(SystemExit):
        build_parser().parse_args([*command.split(), "--help"])
    return out.getvalue()


def on_pre_build(config, **kwargs) -> None:  # noqa: ARG001 (mkdocs hook signature)
    """Write docs/cli.md and copy the tutorial notebook."""
    lines = ["# Command line", "",
             "Generated from the parser at build time (`stepstone COMMAND --help`).", ""]
    from agents.cli import build_parser

    for command in _commands(build_parser()):
        lines += [f"## `stepstone {command}`".replace(" `", " `", 1) if command
                  else "## `stepstone`", "", "```text", _help(command).rstrip(), "```", ""]
    (DOCS / "cli.md").write_text("\n".join(lines))
    shutil.copy(DOCS.parent / "notebooks" / "tutorial.ipynb", DOCS / "tutorial.ipynb")


def on_page_markdown(markdown: str, page, **kwargs) -> str:  # noqa: ARG001
    """The home page is README.md, with its links into docs/ made relative to the site.

    (index.md's snippet include expands only after this hook: the README is read here.)
    """
    if page.file.src_uri == "index.md":
        return (DOCS.parent / "README.md").read_text(encoding="utf-8").replace("](docs/", "](")
    return markdown
