"""Command-line help: a module's docstring's first paragraph as plain text, the help formatter
every command uses (defaults shown, examples kept as written), and a command's parser built
with them."""

from __future__ import annotations

import argparse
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


class HelpFormatter(argparse.HelpFormatter):
    """``--help`` with every option's default and an epilog of examples.

    An option that takes a value and whose help does not name its default already gets
    ``(default: VALUE)`` (``none`` for an option left out by default; a list as its items);
    flags (on when given) and required options get nothing. Lines of the description or
    epilog that start with spaces (example commands) are kept as written; the other lines
    are wrapped as usual."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if (action.default is argparse.SUPPRESS or action.required or action.nargs == 0
                or not action.option_strings or "default" in text.lower()
                or "(required)" in text):
            return action.help
        value = action.default
        if value is None or value == []:
            shown = "none"
        elif isinstance(value, list | tuple):
            shown = " ".join(str(v) for v in value)
        else:
            shown = str(value)
        return f"{text} (default: {shown.replace('%', '%%')})"

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        out: list[str] = []
        prose: list[str] = []

        def flush() -> None:
            if prose:
                out.append(super(HelpFormatter, self)._fill_text(" ".join(prose), width,
                                                                  indent))
                prose.clear()

        for line in text.splitlines():
            if line.startswith(" "):
                flush()
                out.append(indent + line)
            elif not line.strip():
                flush()
                out.append("")
            else:
                prose.append(line.strip())
        flush()
        return "\n".join(out)


def examples(*commands: str) -> str:
    """An epilog listing example command lines (``# comment`` after one is fine)."""
    return "examples:\n" + "\n".join("  " + command for command in commands)


def command_parser(prog: str, about: str, *example_lines: str) -> argparse.ArgumentParser:
    """A command's parser: ``about`` as its description, :class:`HelpFormatter`, and the
    example command lines as its epilog (:func:`examples`)."""
    return argparse.ArgumentParser(prog=prog, description=about, formatter_class=HelpFormatter,
                                   epilog=examples(*example_lines))
