"""Griffe extension of the vsgym site: indented bullet lists in docstrings become lists.

The env docstrings (the envs' specs) write a heading line ending in ":" followed by a
bullet list indented by four spaces, which reads well in ``help()`` but is a
paragraph continuation in Markdown. The list is dedented and set off by a blank line;
Google sections ("Args:", "Returns:", ...) are left to griffe's parser.
"""

from __future__ import annotations

import re

import griffe

SECTIONS = re.compile(r"^(Args|Arguments|Returns|Yields|Raises|Attributes|Examples?|Notes?):$")


def markdown_lists(text: str) -> str:
    """Dedent each 4-space-indented bullet block that follows a non-section line.

    Args:
        text: a docstring, already cleaned (``inspect.cleandoc``).

    Returns:
        The docstring with those blocks as Markdown lists.
    """
    lines = text.split("\n")
    out: list[str] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        out.append(line)
        i += 1
        starts_list = i < len(lines) and lines[i].startswith("    - ")
        if line.rstrip().endswith(":") and not SECTIONS.match(line.strip()) and starts_list:
            out.append("")
            # items ("    - ") and their continuations ("      ")
            while i < len(lines) and lines[i].startswith(("    - ", "      ")):
                out.append(lines[i][4:])
                i += 1
            out.append("")
            # a closing sentence at the list's indent is a paragraph after it
            while i < len(lines) and lines[i].startswith("    ") and lines[i].strip():
                out.append(lines[i][4:])
                i += 1
    return "\n".join(out)


class MarkdownLists(griffe.Extension):
    """Rewrites the docstring of every loaded object (see the module docstring)."""

    def on_instance(self, *, node, obj, agent, **kwargs) -> None:  # noqa: D102
        if obj.docstring is not None:
            obj.docstring.value = markdown_lists(obj.docstring.value)
