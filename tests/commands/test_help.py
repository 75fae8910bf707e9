"""Command-line help: docstrings' first paragraphs as plain text, every default shown, and
examples kept as written."""

import argparse

import pytest

from xaer import commands as cli
from xaer.commands.help import HelpFormatter, description, examples


def test_description_drops_markup_and_joins_the_first_paragraph():
    doc = """``xaer explain``: rows grouped by :mod:`xaer.analysis.grouping`, scored by
    :func:`~xaer.analysis.scoring.best_region`.

    Second paragraph, left out."""
    assert description(doc) == ("xaer explain: rows grouped by xaer.analysis.grouping, scored "
                                "by best_region.")
    assert description(None) == ""


@pytest.mark.parametrize("command", [["table"], ["explain"], ["plot"], ["score"], ["grid"],
                                     ["summarize"], ["evaluate"], ["render"],
                                     ["bench", "train"], ["bench", "replay"]])
def test_every_help_is_plain_text(command, capsys):
    with pytest.raises(SystemExit):
        cli.main([*command, "--help"])
    out = capsys.readouterr().out
    assert "``" not in out and ":mod:" not in out and ":func:" not in out


# Commands whose --help shows every default and an epilog of examples: every command.
WITH_DEFAULTS = [["train"], ["evaluate"], ["explain"], ["score"], ["summarize"], ["grid"],
                 ["render"], ["plot"], ["table"], ["bench", "culture"], ["bench", "env"],
                 ["bench", "replay"], ["bench", "train"]]


def test_every_command_is_checked_for_defaults_and_examples():
    listed = {" ".join(c) for c in WITH_DEFAULTS}
    assert listed == {*cli.COMMANDS, *(f"bench {b}" for b in cli.BENCHMARKS)}


class _Parsed(BaseException):
    """Raised by parse_args in place of parsing: carries the command's parser."""


def _parser_of(command, monkeypatch):
    """The argparse parser ``xaer COMMAND`` builds (caught at its parse_args)."""
    def catch(self, args=None, namespace=None):
        raise _Parsed(self)

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", catch)
    with pytest.raises(_Parsed) as parsed:
        cli.main([*command, "x"])
    return parsed.value.args[0]


@pytest.mark.parametrize("command", WITH_DEFAULTS, ids=" ".join)
def test_every_help_shows_its_defaults_and_examples(command, monkeypatch, capsys):
    parser = _parser_of(command, monkeypatch)
    formatter = parser._get_formatter()
    for action in parser._actions:
        if not action.option_strings or action.nargs == 0 or action.required:
            continue  # positionals, flags (off unless given), required options
        text = formatter._expand_help(action)
        assert "default" in text or "(required)" in text, (command, action.option_strings, text)
    assert parser.epilog.startswith("examples:\n  ")
    monkeypatch.undo()
    with pytest.raises(SystemExit):
        cli.main([*command, "--help"])
    out = capsys.readouterr().out
    assert "\nexamples:\n  " in out
    # example lines are kept whole, not wrapped
    for line in parser.epilog.splitlines()[1:]:
        assert line in out.splitlines()


def test_explain_help_names_its_episodes_and_seed(monkeypatch, capsys):
    with pytest.raises(SystemExit):
        cli.main(["explain", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "episodes per policy and task (default: 200)" in out
    assert "--seed SEED seeds each task's first reset and the policies' random draws " \
           "(default: 0)" in out


def test_the_formatter_shows_defaults_and_keeps_examples():
    parser = argparse.ArgumentParser(prog="p", formatter_class=HelpFormatter,
                                     description="A description long enough to be wrapped "
                                                 "over more than one line of help. " * 3,
                                     epilog=examples("p --n 3 --names a b   # a comment"))
    parser.add_argument("--n", type=int, default=2, help="how many")
    parser.add_argument("--names", nargs="+", default=["x", "y"], help="names")
    parser.add_argument("--out", help="where")
    parser.add_argument("--rate", default=0.5, help="a rate (default 1/2)")
    parser.add_argument("--fast", action="store_true", help="go fast")
    text = " ".join(parser.format_help().split())
    assert "how many (default: 2)" in text and "names (default: x y)" in text
    assert "where (default: none)" in text and "a rate (default 1/2)" in text
    assert "go fast" in text and "go fast (default" not in text
    assert "examples:\n  p --n 3 --names a b   # a comment" in parser.format_help()


def test_top_level_help_has_examples(capsys):
    assert cli.main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "examples:\n  xaer explain" in out and "xaer COMMAND --help" in " ".join(out.split())


def test_render_help_shows_a_run_folder_example_and_the_env_default(capsys):
    with pytest.raises(SystemExit):
        cli.main(["render", "--help"])
    out = capsys.readouterr().out
    assert "\n  xaer render --policy runs/easy --episodes 3 --out easy.mp4" in out
    assert "(default: a run folder's own task)" in " ".join(out.split())
