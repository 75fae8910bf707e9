"""Command-line help from docstrings: the first paragraph, as plain text."""

import pytest

from xaer import cli
from xaer.cli_text import description


def test_description_drops_markup_and_joins_the_first_paragraph():
    doc = """``xaer explain``: rows grouped by :mod:`xaer.analysis.cells`, scored by
    :func:`~xaer.analysis.scoring.best_region`.

    Second paragraph, left out."""
    assert description(doc) == ("xaer explain: rows grouped by xaer.analysis.cells, scored "
                                "by best_region.")
    assert description(None) == ""


@pytest.mark.parametrize("command", [["table"], ["explain"], ["plot"], ["score"], ["grid"],
                                     ["summarize"], ["evaluate"], ["bench", "train"],
                                     ["bench", "replay"]])
def test_every_help_is_plain_text(command, capsys):
    with pytest.raises(SystemExit):
        cli.main([*command, "--help"])
    out = capsys.readouterr().out
    assert "``" not in out and ":mod:" not in out and ":func:" not in out
