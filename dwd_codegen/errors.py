"""Errors of the generator: a bad description (with every problem found) or a failed build."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Problem:
    """One thing wrong in a description, located by file and key path."""

    file: str
    path: str
    message: str
    line: int | None = None

    def __str__(self) -> str:
        where = f"{self.file}:{self.line}" if self.line else self.file
        return f"{where}: {self.path}: {self.message}"


class CodegenError(Exception):
    """Base of the generator's errors; the CLI prints them as lines, exit code 2."""

    def lines(self) -> list[str]:
        return [str(self)]


class SpecError(CodegenError):
    """A module description that cannot be used, with every problem found in it."""

    def __init__(self, problems: list[Problem]):
        self.problems = list(problems)
        super().__init__("\n".join(str(p) for p in self.problems))

    def lines(self) -> list[str]:
        return [str(p) for p in self.problems]


class BuildError(CodegenError):
    """The C compiler or the code generator failed for a module."""
