"""The result object returned by every check of the theory layer.

A check compares a statement printed in Erfanian & Kabganian (2009) with what the derivation
computes. Its verdict is one of :data:`STATUSES`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

__all__ = ["HOLDS", "FAILS", "HOLDS_WITH_CORRECTION", "STATUSES", "CheckResult", "verdict",
           "proof_sections"]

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

    def _repr_html_(self) -> str:
        """The verdict, then the paper's statement, what was derived and the note."""
        from flexdesign.htmlview import repr_html

        return repr_html(f"check {self.id}", proof_sections([asdict(self)], columns=(
            "equations", "status", "statement", "result", "correction", "note")))


def proof_sections(entries: list[dict], *, columns: tuple[str, ...] = ("id", "equations", "status",
                                                                       "note")) -> list:
    """The sections of a proof report's ``entries`` (the fields of :class:`CheckResult`, as
    ``proof_report.json`` holds them), verdicts first: what ``report.html`` of ``flexdesign
    verify``, the proof report's and one check's repr show."""
    from flexdesign.htmlview import Verdict, section, table

    verdicts = [Verdict(e.get("status") != FAILS, f"{e.get('id')} (eq. "
                        f"{', '.join(map(str, e.get('equations', [])))}): {e.get('status')}")
                for e in entries]
    return [section("Verdicts", verdicts=verdicts),
            section("The checks", tables=[table(entries, columns=columns)])]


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
