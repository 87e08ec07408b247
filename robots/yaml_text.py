"""YAML description files (robot, drive sensor, seam, weld program) read into node trees that keep their line
numbers, with one way of saying where a file is not valid YAML, and (``Located``) where in it a value is wrong.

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


class Located:
    """A YAML node (or a plain value from a dict) and where it is (``source``:line, the key path ``where``), for
    one-line errors. A description's reader subclasses it with its ``error`` class and its own value checks."""

    error: type[Exception] = ValueError
    _loader = None

    def __init__(self, node, where: str, source: str):
        self.node, self.where, self.source = node, where, source

    @property
    def is_node(self) -> bool:
        return isinstance(self.node, yaml.Node)

    def fail(self, msg: str) -> Exception:
        """``error("SOURCE:LINE: where: msg")``, to raise (the line where a node has one)."""
        line = f":{self.node.start_mark.line + 1}" if self.is_node else ""
        where = f" {self.where}:" if self.where else ""
        return self.error(f"{self.source}{line}:{where} {msg}")

    def value(self):
        """The plain Python value (a node constructed as yaml.safe_load would)."""
        if not self.is_node:
            return self.node
        if Located._loader is None:
            Located._loader = yaml.SafeLoader("")
        return Located._loader.construct_object(self.node, deep=True)

    def child(self, node, name) -> "Located":
        """An entry: ``name`` a key (where becomes a.b) or "[i]" (where becomes a[i])."""
        where = f"{self.where}.{name}" if self.where and not str(name).startswith("[") else f"{self.where}{name}"
        return type(self)(node, where, self.source)

    def mapping(self, allowed: tuple[str, ...], required: tuple[str, ...] = ()) -> dict:
        """The entries of a mapping by key; unknown, repeated or missing keys refused where they are."""
        out = {}
        if self.is_node:
            if not isinstance(self.node, yaml.MappingNode):
                raise self.fail(f"expected a mapping ({', '.join(allowed)})")
            for k, v in self.node.value:
                key = type(self)(k, self.where, self.source)
                name = key.value()
                if name not in allowed:
                    raise key.fail(f"unknown key {name!r} (known: {', '.join(allowed)})")
                if name in out:
                    raise key.fail(f"key {name!r} given twice")
                out[name] = self.child(v, name)
        else:
            if not isinstance(self.node, dict):
                raise self.fail(f"expected a mapping ({', '.join(allowed)})")
            for name, v in self.node.items():
                if name not in allowed:
                    raise self.fail(f"unknown key {name!r} (known: {', '.join(allowed)})")
                out[name] = self.child(v, name)
        for r in required:
            if r not in out:
                raise self.fail(f"missing key {r!r}")
        return out
