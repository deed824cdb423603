"""Findings of validation rules: :class:`Problem` and the :class:`Rule` base (no pxr).

The rig's rules (:mod:`usdhand.rig.rig_rules`), the mesh's (:mod:`usdhand.io.mesh_rules`) and
the USD attributes' (:mod:`usdhand.usd.rig_check`) all yield these, so `usdhand info` lists
every problem of every kind the same way.
"""
from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np

ERROR, WARNING = "error", "warning"


@dataclass(frozen=True)
class Problem:
    """One finding of a rule: ``where`` (an attribute name, or prim path + attribute) and
    what is wrong."""

    rule: str
    where: str
    message: str
    severity: str = ERROR

    def __str__(self) -> str:
        return f"{self.where}: {self.message}"

    def at(self, prefix: str) -> Problem:
        """The same problem located under ``prefix`` (e.g. the prim path)."""
        return Problem(self.rule, f"{prefix}.{self.where}" if prefix else self.where,
                       self.message, self.severity)


class Rule:
    """A check over one kind of object; subclasses set ``name``/``description`` and implement
    ``check``, yielding problems made with :meth:`error` and :meth:`warning`."""

    name: str = ""
    description: str = ""

    def error(self, where: str, message: str) -> Problem:
        return Problem(self.name, where, message, ERROR)

    def warning(self, where: str, message: str) -> Problem:
        return Problem(self.name, where, message, WARNING)

    def run(self, *args) -> list[Problem]:
        """The rule's problems; an exception inside a rule is reported as a problem of that
        rule (a malformed rig must never crash the validator)."""
        try:
            return list(self.check(*args))
        except Exception as exc:  # noqa: BLE001 (any failure is a finding, not a crash)
            return [self.error("(rule)", f"could not be checked ({type(exc).__name__}: {exc})")]

    def check(self, *args) -> Iterator[Problem]:
        raise NotImplementedError


def errors(problems: Iterable[Problem]) -> list[Problem]:
    return [p for p in problems if p.severity == ERROR]


def bad_count(a: np.ndarray) -> int:
    """How many entries of ``a`` are NaN or infinite."""
    return int(np.size(a) - np.count_nonzero(np.isfinite(a)))
