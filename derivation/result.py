"""The result object returned by every check of the theory layer.

A check compares a statement printed in Erfanian & Kabganian (2009) with what the derivation
computes. Its verdict is one of :data:`STATUSES`.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["HOLDS", "FAILS", "HOLDS_WITH_CORRECTION", "STATUSES", "CheckResult", "verdict"]

HOLDS = "holds"
FAILS = "fails"
HOLDS_WITH_CORRECTION = "holds-with-correction"
#: The statuses a check's result can have.
STATUSES = (HOLDS, FAILS, HOLDS_WITH_CORRECTION)


@dataclass(frozen=True)
class CheckResult:
    """Outcome of one check.

    Attributes
    ----------
    id : str
        Stable identifier, e.g. ``"tip_boundary_conditions"``.
    equations : tuple of int
        The paper's equation numbers the check covers.
    status : str
        One of ``"holds"``, ``"fails"``, ``"holds-with-correction"``.
    statement : str
        The paper's claim, LaTeX.
    result : str
        What the derivation gives, LaTeX.
    correction : str or None
        The corrected statement (LaTeX) when the printed one does not hold, else ``None``.
    note : str
        Plain-text explanation of how the verdict was computed.
    """

    id: str
    equations: tuple[int, ...]
    status: str
    statement: str
    result: str
    correction: str | None
    note: str

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"status must be one of {STATUSES}, got {self.status!r}")
        if (self.correction is None) != (self.status == HOLDS):
            raise ValueError(
                f"check {self.id!r}: a correction is required exactly when status is not 'holds'"
            )


def verdict(printed_ok: bool, corrected_ok: bool) -> str:
    """Map two computed booleans to a status.

    Parameters
    ----------
    printed_ok : bool
        Whether the statement as printed was shown to hold.
    corrected_ok : bool
        Whether the corrected statement was shown to hold (ignored when ``printed_ok``).

    Returns
    -------
    str
        ``"holds"`` if the printed statement holds, ``"holds-with-correction"`` if only the
        corrected one does, ``"fails"`` otherwise.
    """
    if printed_ok:
        return HOLDS
    return HOLDS_WITH_CORRECTION if corrected_ok else FAILS
