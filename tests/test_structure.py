"""Size limits on the functions of ``src/xaer``, so that a function stays readable as one piece.

- No function is longer than ``MAX_LINES`` lines (from its ``def`` to its last line) unless its
  docstring says why it is one function, in a sentence starting with ``MARKER``: a compiled
  kernel whose locals would cost each step to hand between calls, a list of checks, a loop
  restated from another library.
- No numba-compiled function (decorated ``@njit``, ``@nb.njit``, ``@numba.njit``, or the same
  with ``jit``) takes more than ``MAX_KERNEL_PARAMETERS`` parameters: a kernel of many arrays
  takes them in tuples of the arrays that belong together (as ``replay._sset_kernels`` does).
"""

from __future__ import annotations

import ast
import textwrap
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "xaer"
MAX_LINES = 80
MAX_KERNEL_PARAMETERS = 12
MARKER = "One function on purpose:"
NUMBA_DECORATORS = {f"{prefix}{name}" for prefix in ("", "nb.", "numba.")
                    for name in ("njit", "jit")}

Function = ast.FunctionDef | ast.AsyncFunctionDef


def _functions(source: str) -> list[Function]:
    return [node for node in ast.walk(ast.parse(source))
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)]


def _says_why(function: Function) -> bool:
    """Whether the docstring has the marker sentence (its line breaks folded)."""
    return MARKER in " ".join((ast.get_docstring(function) or "").split())


def too_long(source: str) -> list[str]:
    """``name (N lines)`` of every function over ``MAX_LINES`` without the marker."""
    return [f"{f.name} ({f.end_lineno - f.lineno + 1} lines)" for f in _functions(source)
            if f.end_lineno is not None and f.end_lineno - f.lineno + 1 > MAX_LINES
            and not _says_why(f)]


def _is_numba(decorator: ast.expr) -> bool:
    target = decorator.func if isinstance(decorator, ast.Call) else decorator
    return ast.unparse(target) in NUMBA_DECORATORS


def kernels_with_many_parameters(source: str) -> list[str]:
    """``name (N parameters)`` of every numba-compiled function over the limit."""
    found = []
    for f in _functions(source):
        if not any(_is_numba(d) for d in f.decorator_list):
            continue
        a = f.args
        count = (len(a.posonlyargs) + len(a.args) + len(a.kwonlyargs) + (a.vararg is not None)
                 + (a.kwarg is not None))
        if count > MAX_KERNEL_PARAMETERS:
            found.append(f"{f.name} ({count} parameters)")
    return found


def _over_src(check) -> list[str]:
    return [f"{path.relative_to(SRC.parent)}: {what}"
            for path in sorted(SRC.rglob("*.py")) for what in check(path.read_text())]


def test_no_long_function_without_a_reason() -> None:
    found = _over_src(too_long)
    assert not found, (f"split these functions, or say in the docstring why each is one "
                       f"function ('{MARKER} ...'):\n" + "\n".join(found))


def test_no_kernel_takes_more_than_twelve_parameters() -> None:
    found = _over_src(kernels_with_many_parameters)
    assert not found, ("pass these kernels' arrays in tuples of the ones that belong "
                       "together:\n" + "\n".join(found))


def _function_of(lines: int, docstring: str = "Short.") -> str:
    body = "\n".join(f"    x{i} = {i}" for i in range(lines - 2))
    return f'def f():\n    """{docstring}"""\n{body}\n'


def test_the_checks_find_violations() -> None:
    assert too_long(_function_of(MAX_LINES)) == []
    assert too_long(_function_of(MAX_LINES + 1)) == [f"f ({MAX_LINES + 1} lines)"]
    reason = f"Long.\n\n    {MARKER} the\n    reason."
    assert too_long(_function_of(MAX_LINES + 1, reason)) == []
    nested = "def outer():\n" + textwrap.indent(_function_of(MAX_LINES + 1), "    ")
    assert "f (81 lines)" in too_long(nested)

    def kernel(parameters: int, decorator: str) -> str:
        names = ", ".join(f"a{i}" for i in range(parameters))
        return f"{decorator}\ndef k({names}):\n    pass\n"

    for decorator in ("@nb.njit(cache=True)", "@numba.njit", "@njit", "@nb.jit(nopython=True)"):
        assert kernels_with_many_parameters(kernel(MAX_KERNEL_PARAMETERS, decorator)) == []
        assert kernels_with_many_parameters(kernel(MAX_KERNEL_PARAMETERS + 1, decorator)) == [
            f"k ({MAX_KERNEL_PARAMETERS + 1} parameters)"]
    assert kernels_with_many_parameters(kernel(MAX_KERNEL_PARAMETERS + 1, "@staticmethod")) == []
