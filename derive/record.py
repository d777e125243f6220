"""One record of the derivation report, and the verdicts it may carry.

``agrees``, ``differs`` and ``not checkable`` are verdicts on the paper: the printed
equation follows from the derivation (or from the paper's own preceding equations),
does not, or is a definition, assumption or design choice with nothing to derive it
from (the detail says why and what was checked of it).  ``design`` marks a record about
wipcas's own modelling or design (body-mounted motors, the corrected controller's
single surface): it is not an agreement with the paper and is not counted as one.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

AGREES, DIFFERS, NOT_CHECKABLE, DESIGN = "agrees", "differs", "not checkable", "design"
#: verdicts on the paper's equations
PAPER_VERDICTS = (AGREES, DIFFERS, NOT_CHECKABLE)
VERDICTS = PAPER_VERDICTS + (DESIGN,)


@dataclass(frozen=True)
class Record:
    item: str
    equation: str
    printed: str
    derived: str
    verdict: str
    detail: str

    def __post_init__(self):
        if self.verdict not in VERDICTS:
            raise ValueError(f"{self.item}: verdict = {self.verdict!r}, expected one of {VERDICTS}")

    def as_dict(self):
        return asdict(self)


#: the paper's numbered equations that the report must cover
COVERED = range(7, 73)


def equation_numbers(equation: str) -> set[int]:
    """The paper's equation numbers an ``equation`` field names: "(49)" -> {49},
    "(62)-(65)" -> {62..65}, "(60), Remark 2" -> {60}; "Section 2.3" -> set()."""
    import re
    out: set[int] = set()
    for a, b in re.findall(r"\((\d+)\)(?:\s*[-\u2013]\s*\((\d+)\))?", equation):
        lo, hi = int(a), int(b or a)
        out.update(range(lo, hi + 1))
    return out


def coverage(records) -> dict[int, list]:
    """Equation number -> the records on the paper (design records excluded) that name it."""
    cov: dict[int, list] = {n: [] for n in COVERED}
    for r in records:
        if r.verdict == DESIGN:
            continue
        for n in equation_numbers(r.equation):
            if n in cov:
                cov[n].append(r)
    return cov
