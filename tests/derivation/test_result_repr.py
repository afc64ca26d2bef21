"""Issue 30, item 3: a derivation check and the proof report show themselves in a notebook
(``_repr_html_``): the verdict first, then the paper's statement and what was derived."""

from __future__ import annotations

from html import unescape

from htmlparts import Html

from flexdesign.derivation.report import ProofReport, report_entries
from flexdesign.derivation.result import FAILS, HOLDS, HOLDS_WITH_CORRECTION, CheckResult

HELD = CheckResult("sum_rule", (3, 4), HOLDS, r"a + b = c", r"c", None, "simplify(a + b - c) == 0")
FIXED = CheckResult("sign_slip", (12,), HOLDS_WITH_CORRECTION, r"x = -y", r"x = y", r"x = y",
                    "the printed sign is wrong")
BROKEN = CheckResult("bound_40", (39, 40), FAILS, r"V \le 0", r"V > 0 \text{ at } x = 1",
                     r"\text{no bound}", "a counter-example <x = 1>")


def test_one_check_shows_its_verdict_then_statement_result_and_note():
    html = BROKEN._repr_html_()
    page = Html(html)
    assert page.order == ["verdicts", "table"]
    assert page.verdicts == [("fail", "bound_40 (eq. 39, 40): fails")]
    (row,) = page.records(column="statement")
    assert row == {"equations": "39, 40", "status": "fails", "statement": r"V \le 0",
                   "result": r"V > 0 \text{ at } x = 1", "correction": r"\text{no bound}",
                   "note": "a counter-example <x = 1>"}
    assert "a counter-example &lt;x = 1&gt;" in html            # text is escaped, never markup


def test_the_proof_report_lists_a_verdict_per_check_in_paper_order_then_the_table():
    proof = ProofReport((HELD, FIXED, BROKEN))
    assert proof == (HELD, FIXED, BROKEN)                        # still the tuple run_checks gave
    page = Html(proof._repr_html_())
    assert [(c, unescape(t)) for c, t in page.verdicts] == [
        ("pass", "sum_rule (eq. 3, 4): holds"),
        ("pass", "sign_slip (eq. 12): holds-with-correction"),
        ("fail", "bound_40 (eq. 39, 40): fails")]
    rows = page.records(column="id")
    assert [r["id"] for r in rows] == [e["id"] for e in report_entries(proof)]
    assert [r["status"] for r in rows] == [HOLDS, HOLDS_WITH_CORRECTION, FAILS]
