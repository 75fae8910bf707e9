"""Docstrings as command-line help: a module's first paragraph, as plain text."""

from __future__ import annotations

import re

_ROLE = re.compile(r":[a-z]+:`(~?)([^`]+)`")  # :mod:`a.b` -> a.b; :func:`~a.b` -> b
_LITERAL = re.compile(r"``([^`]+)``")


def description(doc: str | None) -> str:
    """The first paragraph of ``doc`` on one line, without reStructuredText markup."""
    paragraph = (doc or "").strip().split("\n\n")[0]
    text = " ".join(line.strip() for line in paragraph.splitlines())
    text = _ROLE.sub(lambda m: m.group(2).rpartition(".")[2] if m.group(1) else m.group(2),
                     text)
    return _LITERAL.sub(r"\1", text).replace("\\ ", "")
