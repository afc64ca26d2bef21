"""What the check computes only when it is read: the loops of a row (LazyVerdicts) and the names
of the poles (PoleNames) -- and that reading them gives what the eager computation gives."""

from __future__ import annotations

import pickle

import pytest

from flexdesign.analysis import check, poles
from flexdesign.analysis.check import LazyVerdicts, check_stability
from flexdesign.analysis.truncation import LoopFamily, loop_family
from flexdesign.params import load_params

PARAMS = load_params(None)
ROBUST = PARAMS.with_overrides({"controller": {"k_m": 0.1, "gamma_1": 0.1}})
KW = dict(min_pm=30.0, min_gm=6.0, delay_samples=1, sampled=True, controller="adaptive")


@pytest.fixture
def counted(monkeypatch):
    """Counts of the loop analyses and of the pole namings a check makes."""
    counts = {"loops": 0, "names": 0}
    eigen, named = check.eigen_margins, poles.PoleNames._decomposition

    def eigen_counted(*a, **k):
        counts["loops"] += 1
        return eigen(*a, **k)

    def named_counted(self):
        if self._named is None:
            counts["names"] += 1
        return named(self)

    monkeypatch.setattr(check, "eigen_margins", eigen_counted)
    monkeypatch.setattr(poles.PoleNames, "_decomposition", named_counted)
    return counts


def test_a_study_reads_only_the_loops_the_convergence_needs(counted):
    # the paper's gains converge at N = 6 over rows N = 3 .. 8 (24 loops); the windows 3 and 4
    # stop at their first loop, the window 5 at its second, so rows 3, 4 and 5 are mostly unread;
    # the peak velocity's loops are the dwell's to the bit, analysed once
    result = check_stability(PARAMS, lag_margin=False)
    assert result.modes_used == 6 and [r.modes for r in result.convergence] == [3, 4, 5, 6, 7, 8]
    assert counted["loops"] == 1 + 1 + 2 + 3 * 2
    # nothing is named until the failures are read: then the unstable sampled loop at the N used
    # (the same loop at both points)
    assert not result.passed and counted["names"] == 0
    assert sum("unstable" in f for f in result.failures) == 2
    assert sum(not v.stable for v in result.verdicts) == 2 and counted["names"] == 1
    table = result.convergence_table()  # the table reads every loop of every row
    assert counted["loops"] == 6 * 2 and "UNSTABLE" in table
    assert counted["names"] == 1  # the table prints no pole names


def test_identical_points_share_their_analysis_and_nothing_else(counted, monkeypatch):
    lugre = PARAMS.with_overrides({"friction": {"model": "lugre"}})
    families = {name: [loop_family(p, point=pt, top_modes=8) for pt in ("dwell", "peak_velocity")]
                for name, p in (("paper", PARAMS), ("lugre", lugre))}
    assert families["paper"][0].same_loops(families["paper"][1])
    assert not families["lugre"][0].same_loops(families["lugre"][1])
    shared = check_stability(PARAMS)  # with the lag margins
    table = shared.convergence_table()
    assert counted["loops"] == 12
    monkeypatch.setattr(LoopFamily, "same_loops", lambda self, other: False)
    alone = check_stability(PARAMS)
    assert alone.convergence_table() == table and counted["loops"] == 12 + 24
    assert [r.verdicts for r in alone.convergence] == [r.verdicts for r in shared.convergence]
    assert alone.failures == shared.failures and alone.lag_margin_s == shared.lag_margin_s


def test_a_passing_check_names_no_pole(counted):
    result = check_stability(ROBUST, lag_margin=False)
    assert result.passed and counted["names"] == 0
    assert result.verdicts[0].worst_pole  # read on demand
    assert counted["names"] == 1


def test_the_lazy_rows_equal_the_rows_read_at_once():
    row_of = check._eigen_rows(PARAMS, 8, **KW)
    lazy = row_of(5)
    assert isinstance(lazy.verdicts, LazyVerdicts) and len(lazy.verdicts) == 4
    last = lazy.verdicts[-1]  # read out of order
    eager = tuple(check._eigen_rows(PARAMS, 8, **KW)(5).verdicts)
    assert last == eager[3] and lazy.verdicts == eager and lazy.verdicts[1:3] == eager[1:3]
    assert [v.failures for v in lazy.verdicts] == [v.failures for v in eager]
    assert [v.worst_pole for v in lazy.verdicts] == [v.worst_pole for v in eager]
    with pytest.raises(IndexError):
        lazy.verdicts[4]
    copy = pickle.loads(pickle.dumps(row_of(4)))
    assert isinstance(copy.verdicts, tuple) and copy.verdicts == row_of(4).verdicts


def test_an_instability_reads_as_the_reference_writes_it():
    fast = check._eigen_rows(PARAMS, 8, **KW)(3)
    ref = check._sweep_rows(PARAMS, 8, **KW)(3)
    unstable = [(a, b) for a, b in zip(fast.verdicts, ref.verdicts, strict=True) if not b.stable]
    assert unstable
    for a, b in unstable:
        assert isinstance(a.reasons[0], check.Instability) and a.reasons == b.reasons
        assert "mode 3 (clamped 115.4 Hz)" in a.failures[0]
        assert a.failures[0].split("|z| = ")[0] == b.failures[0].split("|z| = ")[0]
