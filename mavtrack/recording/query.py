"""Rerun's entity-path query rules, as the 0.41 viewer evaluates a view's contents.

A query is a list of rules ``+ PATH`` (include, the default) or ``- PATH`` (exclude);
``$origin`` is replaced by the view's origin. ``PATH/**`` matches PATH and everything below
it; ``/**`` is a wildcard only at the end: ``/**/distance`` is a literal path that matches
nothing. When several rules match, the most specific (deepest) wins, an exact path beating
a subtree of the same depth; between equals the last wins. No match: excluded.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass


def _parts(path: str) -> tuple[str, ...]:
    return tuple(p for p in path.split("/") if p)


@dataclass(frozen=True)
class Rule:
    include: bool
    parts: tuple[str, ...]
    subtree: bool

    def matches(self, entity: tuple[str, ...]) -> bool:
        if self.subtree:
            return entity[: len(self.parts)] == self.parts
        return entity == self.parts

    @property
    def specificity(self) -> tuple[int, int]:
        return (len(self.parts), 0 if self.subtree else 1)


def parse_rules(expressions: str | Sequence[str], origin: str = "/") -> list[Rule]:
    """Parse query lines (a newline-separated string or a list of them)."""
    lines = expressions.splitlines() if isinstance(expressions, str) else list(expressions)
    rules = []
    for raw in lines:
        for line in raw.splitlines():
            s = line.strip()
            if not s:
                continue
            include = True
            if s[0] in "+-":
                include, s = s[0] == "+", s[1:].strip()
            s = s.replace("$origin", origin)
            subtree = s == "**" or s.endswith("/**")
            if subtree:
                s = s[:-2]
            rules.append(Rule(include, _parts(s), subtree))
    return rules


def is_included(rules: Sequence[Rule], entity: str) -> bool:
    parts = _parts(entity)
    best: Rule | None = None
    for r in rules:
        if r.matches(parts) and (best is None or r.specificity >= best.specificity):
            best = r
    return best is not None and best.include


def matching(expressions: str | Sequence[str], origin: str, entities: Iterable[str]) -> list[str]:
    """The entities a view with this origin and contents query would show."""
    rules = parse_rules(expressions, origin)
    return sorted(e for e in entities if is_included(rules, e))


def is_under(entity: str, origin: str) -> bool:
    """Whether ``entity`` is ``origin`` or below it."""
    o, e = _parts(origin), _parts(entity)
    return e[: len(o)] == o
