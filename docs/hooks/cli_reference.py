"""MkDocs hook: the CLI reference page is rendered from ``codegen.cli.build_parser``.

The marker ``<!-- cli-reference -->`` in ``reference/cli.md`` becomes the ``--help`` text of
the top-level parser and of every verb, so the page cannot drift from the parser.
"""

from __future__ import annotations

import argparse
import os

MARKER = "<!-- cli-reference -->"


def cli_reference() -> str:
    """The Markdown of every verb's ``--help`` (80 columns, so the text is the same anywhere)."""
    os.environ["COLUMNS"] = "80"  # argparse wraps to the terminal width
    from codegen.cli import build_parser

    ap = build_parser()
    verbs = next(a for a in ap._actions if isinstance(a, argparse._SubParsersAction))
    parts = ["## nhcodegen", "", "```text", ap.format_help().rstrip(), "```", ""]
    for name, sub in verbs.choices.items():
        parts += [f"## {name}", "", "```text", sub.format_help().rstrip(), "```", ""]
    return "\n".join(parts)


def on_page_markdown(markdown: str, page, config, files) -> str:  # noqa: ANN001 (MkDocs API)
    if MARKER in markdown:
        return markdown.replace(MARKER, cli_reference())
    return markdown
