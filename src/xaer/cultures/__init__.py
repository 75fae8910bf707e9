"""Cultures: rulesets as argumentation frameworks, their dialogue-game explainer, and
their compiled lookup-table form."""

from xaer.cultures.compiled import CompiledCulture
from xaer.cultures.culture import Culture, PropertyDraw
from xaer.cultures.framework import Argument, Condition, Move, Verdict
from xaer.cultures.loader import BUILTIN, CultureError, load_culture, parse_culture

__all__ = [
    "BUILTIN",
    "Argument",
    "CompiledCulture",
    "Condition",
    "Culture",
    "CultureError",
    "Move",
    "PropertyDraw",
    "Verdict",
    "load_culture",
    "parse_culture",
]
