"""Sizes a reader can hold (issue 23 item 4), kept by a test.

* **Functions.**  No function of the project's code (``twin``, ``identification``,
  ``controllers``, ``experiments``, ``models``, ``benchmarks``, ``scripts``) runs over
  :data:`MAX_CODE_LINES` lines of code.  A *code line* is a non-blank line of the function's
  source, from its first statement after the docstring to its last line, that is not a comment
  alone (a nested function's lines count in its parent too).  :data:`LONG` would name a
  function still above the limit with its owner or reason; it is empty (every function is
  within the limit).  A listed function that is no longer long (or no longer exists) fails the
  test too, so the list stays true.
* **``# fmt: skip``.**  The formatter is switched off only where a table's column alignment
  carries meaning.  Precisely: a ``# fmt: skip`` comment must end a logical line (one statement,
  or a compound statement's header) that spans at least two physical lines and is *aligned*: on
  one of its lines a token is preceded by a padding of two or more spaces after another token of
  the same line (padding the formatter would remove), and another of its lines has a token (not
  the first of that line) starting at the same column: the padding lines a column up.  A
  ``# fmt: off`` must be closed by a ``# fmt: on`` in the same file, and the lines between them
  must be aligned in the same sense.  :data:`SKIP_FILES` would name a file whose markers are
  not cleaned yet with its count of unaligned markers (exact: the count only goes down); it is
  empty: every unaligned marker is gone.
* **Speed.**  One AST pass over the code per session (:func:`long_functions` is cached), about
  1 s of CPU for the whole module.
"""

from __future__ import annotations

import ast
import functools
import io
import tokenize
from collections import defaultdict
from collections.abc import Iterator, Sequence
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: The directories whose functions are measured.
CODE_DIRS: tuple[str, ...] = (
    "twin",
    "identification",
    "controllers",
    "experiments",
    "models",
    "benchmarks",
    "scripts",
)
#: Where ``# fmt:`` markers are checked: the code and the tests.
SKIP_DIRS: tuple[str, ...] = (*CODE_DIRS, "tests")
MAX_CODE_LINES = 80

#: Functions still longer than :data:`MAX_CODE_LINES`: ``path::qualified name`` -> owner/reason.
LONG: dict[str, str] = {}

#: Files with ``# fmt: skip`` markers not yet cleaned: path -> count of unaligned markers.
SKIP_FILES: dict[str, int] = {}


def _python_files(dirs: Sequence[str]) -> Iterator[Path]:
    for d in dirs:
        yield from sorted((ROOT / d).rglob("*.py"))


def _rel(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


def code_lines(node: ast.FunctionDef | ast.AsyncFunctionDef, lines: Sequence[str]) -> int:
    """Count the code lines of one function (the definition above, docstring excluded).

    Parameters
    ----------
    node
        The function's AST node.
    lines
        The module's source lines.

    Returns
    -------
    int
        Non-blank, non-comment-only lines from the first statement after the docstring to the
        function's last line.
    """
    body = node.body
    first = body[0]
    has_doc = (
        isinstance(first, ast.Expr)
        and isinstance(first.value, ast.Constant)
        and isinstance(first.value.value, str)
    )
    start = (first.end_lineno or first.lineno) + 1 if has_doc else first.lineno
    end = node.end_lineno or node.lineno
    return sum(1 for s in lines[start - 1 : end] if s.strip() and not s.strip().startswith("#"))


def function_sizes(source: str) -> dict[str, int]:
    """Map every function of a module (qualified name, ``Class.method``) to its code lines."""
    tree = ast.parse(source)
    lines = source.splitlines()
    out: dict[str, int] = {}

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
                name = f"{prefix}{child.name}"
                out[name] = max(out.get(name, 0), code_lines(child, lines))
                visit(child, f"{name}.")
            elif isinstance(child, ast.ClassDef):
                visit(child, f"{prefix}{child.name}.")
            else:
                visit(child, prefix)

    visit(tree, "")
    return out


@functools.cache
def long_functions() -> dict[str, int]:
    """Every function of :data:`CODE_DIRS` over :data:`MAX_CODE_LINES`: key -> code lines
    (read once per session)."""
    out = {}
    for path in _python_files(CODE_DIRS):
        for name, n in function_sizes(path.read_text(encoding="utf-8")).items():
            if n > MAX_CODE_LINES:
                out[f"{_rel(path)}::{name}"] = n
    return out


def _logical_lines(source: str) -> Iterator[list[tokenize.TokenInfo]]:
    """The tokens of each logical line (comments alone on their lines dropped)."""
    current: list[tokenize.TokenInfo] = []
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type in (tokenize.NEWLINE, tokenize.ENDMARKER):
            if current:
                current.append(tok)
                yield current
            current = []
        elif tok.type in (tokenize.INDENT, tokenize.DEDENT, tokenize.NL) and not current:
            continue
        elif tok.type == tokenize.COMMENT and not current:
            yield [tok]  # a comment on a line of its own (``# fmt: off`` / ``on``)
        else:
            current.append(tok)


def aligned(tokens: Sequence[tokenize.TokenInfo]) -> bool:
    """Whether a token run is column-aligned (the definition in the module docstring)."""
    padded: set[tuple[int, int]] = set()  # (line, column) of a token after >= 2 spaces
    starts: dict[int, set[int]] = defaultdict(set)  # column -> lines with a token starting there
    prev: tokenize.TokenInfo | None = None
    for tok in tokens:
        if tok.type in (tokenize.NL, tokenize.NEWLINE):
            prev = None
            continue
        if tok.type == tokenize.COMMENT:
            continue
        if prev is not None and prev.end[0] == tok.start[0]:  # not the first token of its line
            starts[tok.start[1]].add(tok.start[0])
            if tok.start[1] - prev.end[1] >= 2:
                padded.add(tok.start)
        prev = tok
    return any(starts[col] - {line} for line, col in padded)


def unaligned_markers(source: str) -> list[str]:
    """The ``# fmt:`` markers of a module that break the rule, as ``line N: why``."""
    bad: list[str] = []
    logical = list(_logical_lines(source))
    open_at: int | None = None
    inside: list[tokenize.TokenInfo] = []
    for tokens in logical:
        comments = [t for t in tokens if t.type == tokenize.COMMENT]
        marks = [t for t in comments if t.string.replace(" ", "").startswith("#fmt:")]
        for mark in marks:
            kind = mark.string.replace(" ", "")[len("#fmt:") :]
            line = mark.start[0]
            if kind == "skip":
                spans = len({t.start[0] for t in tokens if t.type != tokenize.COMMENT})
                if spans < 2 or not aligned(tokens):
                    bad.append(
                        f"line {line}: fmt: skip on a statement that is not an aligned table"
                    )
            elif kind == "off":
                open_at, inside = line, []
            elif kind == "on":
                if open_at is None:
                    bad.append(f"line {line}: fmt: on without fmt: off")
                elif not aligned(inside):
                    bad.append(f"line {open_at}: fmt: off around lines that are not aligned")
                open_at = None
        if open_at is not None and not marks:
            inside.extend(tokens)
    if open_at is not None:
        bad.append(f"line {open_at}: fmt: off never closed")
    return bad


# ----------------------------------------------------------------------------------- the checks
def test_no_function_over_the_limit_outside_the_list() -> None:
    found = long_functions()
    new = {k: n for k, n in found.items() if k not in LONG}
    assert not new, (
        f"functions over {MAX_CODE_LINES} code lines (split them into helpers with one job "
        f"each): {new}"
    )


def test_the_list_of_long_functions_stays_true() -> None:
    found = long_functions()
    stale = sorted(k for k in LONG if k not in found)
    assert not stale, f"no longer over {MAX_CODE_LINES} code lines: remove from LONG: {stale}"


def test_fmt_markers_only_around_aligned_tables() -> None:
    counts: dict[str, int] = {}
    for path in _python_files(SKIP_DIRS):
        source = path.read_text(encoding="utf-8")
        if "fmt:" not in source:
            continue
        bad = unaligned_markers(source)
        if bad:
            counts[_rel(path)] = len(bad)
            if _rel(path) not in SKIP_FILES:
                pytest.fail(f"{_rel(path)}: {bad}")
    assert counts == SKIP_FILES, (
        "SKIP_FILES must name each file with unaligned markers and its exact count "
        f"(found {counts})"
    )


# ------------------------------------------------------------------- the checker sees each break
def test_counter_counts_code_lines_only() -> None:
    src = (
        'def f():\n    """Doc.\n\n    More.\n    """\n    # a comment\n    a = 1\n\n    return a\n'
    )
    assert function_sizes(src) == {"f": 2}
    src = (
        "class C:\n    def m(self):\n        def inner():\n            return 1\n"
        "        return inner\n"
    )
    assert function_sizes(src) == {"C.m": 3, "C.m.inner": 1}


def test_checker_sees_a_long_function() -> None:
    body = "".join(f"    x{i} = {i}\n" for i in range(MAX_CODE_LINES + 1))
    assert function_sizes(f"def f():\n{body}")["f"] == MAX_CODE_LINES + 1


def test_checker_refuses_unaligned_and_keeps_aligned_markers() -> None:
    wrapped = "x = f(a,\n      b)  # fmt: skip\n"
    one_line = "x = [1,  2]  # fmt: skip\n"
    table = "T = [\n    (1,  2.0, 'a'),\n    (10, 2.0, 'b'),\n]  # fmt: skip\n"
    header = "for k, v in ((1,  'a'),\n             (22, 'b')):  # fmt: skip\n    pass\n"
    assert unaligned_markers(wrapped) and unaligned_markers(one_line)
    assert unaligned_markers(table) == [] and unaligned_markers(header) == []
    off_table = "# fmt: off\nT = [\n    (1,  2),\n    (10, 20),\n]\n# fmt: on\n"
    off_plain = "# fmt: off\nx = f(a,\n      b)\n# fmt: on\n"
    assert unaligned_markers(off_table) == []
    assert unaligned_markers(off_plain) and unaligned_markers("# fmt: off\nx = 1\n")
