"""YAML description files (robot, drive sensor, seam, weld program) read into node trees that keep their line
numbers, with one way of saying where a file is not valid YAML.

Here rather than in gateway/ because robots/ is the package every side may import (DESIGN.md §3)."""
from __future__ import annotations

from pathlib import Path

import yaml


def read_text(path: Path, error: type[Exception], what: str = "") -> str:
    """The file's text; an unreadable file is ``error("PATH: cannot read[ WHAT]: reason")``."""
    try:
        return Path(path).read_text(encoding="utf-8")
    except OSError as err:
        raise error(f"{path}: cannot read{' ' + what if what else ''}: {err.strerror or err}") from None


def compose(text: str, source: str, error: type[Exception]) -> yaml.Node | None:
    """The YAML node tree of ``text`` (None for an empty document). Invalid YAML is
    ``error("SOURCE:LINE: not valid YAML: problem[ (context started on line N)]")``."""
    try:
        return yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as err:
        raise error(f"{source}{where_not_valid(err)}") from None


def where_not_valid(err: yaml.YAMLError) -> str:
    """":LINE: not valid YAML: problem", the line (1-based) where the parser gave up, and where the construct it
    was in began when that is another line (an unclosed bracket)."""
    mark = getattr(err, "problem_mark", None) or getattr(err, "context_mark", None)
    where = f":{mark.line + 1}" if mark is not None else ""
    problem = getattr(err, "problem", None) or getattr(err, "context", None) or str(err).splitlines()[0]
    ctx, ctx_mark = getattr(err, "context", None), getattr(err, "context_mark", None)
    if ctx and ctx_mark is not None and mark is not None and ctx_mark.line != mark.line:
        problem += f" ({ctx} started on line {ctx_mark.line + 1})"
    return f"{where}: not valid YAML: {problem}"
