"""Errors that reach the user as clean messages, never as tracebacks.

Every problem found in a mission carries where it is (file, line, column), which
node it concerns (a stable path like ``main/pick_place/grasp``), what is wrong and
a hint. The CLI prints them and exits with status 2.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from dataclasses import dataclass


@dataclass(frozen=True)
class Loc:
    """A position in a source file; line and column are 1-based."""

    file: str
    line: int = 0
    col: int = 0

    def __str__(self) -> str:
        if self.line <= 0:
            return self.file
        return f"{self.file}:{self.line}:{self.col}"


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a mission."""

    message: str
    loc: Loc | None = None
    path: str = ""
    hint: str = ""

    def __str__(self) -> str:
        parts = []
        if self.loc is not None:
            parts.append(f"{self.loc}:")
        if self.path:
            parts.append(f"[{self.path}]")
        parts.append(self.message)
        text = " ".join(parts)
        if self.hint:
            text += f"\n    hint: {self.hint}"
        return text


class PogsError(Exception):
    """Base of every error pogs-bt reports to a user without a traceback."""

    exit_code = 2


class MissionError(PogsError):
    """One or more problems in a mission file; all are reported, not only the first."""

    def __init__(self, problems: Iterable[Problem]):
        self.problems = list(problems)
        super().__init__("\n".join(str(p) for p in self.problems))


class DriverError(PogsError):
    """A device could not be reached or refused a command; names the device and what to check."""

    exit_code = 3


def did_you_mean(word: str, candidates: Iterable[str]) -> str:
    """A 'did you mean ...?' hint, or a list of what exists when nothing is close."""
    options = sorted(set(candidates))
    close = difflib.get_close_matches(word, options, n=3, cutoff=0.6)
    if close:
        return "did you mean " + " or ".join(repr(c) for c in close) + "?"
    if not options:
        return ""
    shown = ", ".join(options[:12]) + (", ..." if len(options) > 12 else "")
    return f"known: {shown}"
