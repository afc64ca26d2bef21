"""Tests for flexdesign.derivation.report: the checks, the JSON schema, the markdown and atomic writes."""

import json

import pytest

from flexdesign.derivation import report
from flexdesign.derivation.errors import ParameterError
from flexdesign.derivation.result import STATUSES, CheckResult

KEYS = {"id", "equations", "status", "statement", "result", "correction", "note"}

EXPECTED = {
    "link_energy_rate": "holds-with-correction",
    "tip_boundary_conditions": "holds-with-correction",
    "clamped_frequency_equation": "holds",
    "free_hub_frequency_equation": "holds",
    "clamped_mode_orthogonality": "holds",
    "clamped_modal_identities": "holds",
    "reference_acceleration_18": "holds",
    "sliding_dynamics_19": "holds",
    "lyapunov_derivative_27": "holds",
    "closed_loop_28": "holds",
    "identity_29": "holds",
    "adaptation_law_23": "holds-with-correction",
    "adaptation_laws_31_33": "holds",
    "bound_34": "holds",
    "bound_36": "holds",
    "asymptotic_conclusion": "fails",
    "assertion_1": "holds-with-correction",
    "integral_limit_15": "holds-with-correction",
    "smoothing_constant_37": "holds",
    "smoothed_bound_38": "holds",
    "smoothed_bound_39": "holds-with-correction",
    "residual_set_40": "fails",
    "smoothed_regressor_42": "holds-with-correction",
}


@pytest.fixture(scope="module")
def results():
    return report.run_checks()


@pytest.mark.slow
def test_every_verdict(results):
    assert {r.id: r.status for r in results} == EXPECTED
    for r in results:
        assert isinstance(r, CheckResult)
        assert all(isinstance(n, int) for n in r.equations)


@pytest.mark.slow
def test_json_schema_and_markdown(results, tmp_path):
    md_path, json_path = report.write_report(tmp_path / "out", results=results)
    assert md_path == tmp_path / "out" / "proof_report.md"
    assert json_path == tmp_path / "out" / "proof_report.json"
    entries = json.loads(json_path.read_text(encoding="utf-8"))
    assert isinstance(entries, list) and len(entries) == len(results)
    for entry in entries:
        assert set(entry) == KEYS
        assert isinstance(entry["id"], str)
        assert entry["status"] in STATUSES
        assert isinstance(entry["equations"], list) and entry["equations"]
        assert all(isinstance(n, int) and not isinstance(n, bool) for n in entry["equations"])
        assert all(isinstance(entry[k], str) for k in ("statement", "result", "note"))
        if entry["status"] == "holds":
            assert entry["correction"] is None
        else:
            assert isinstance(entry["correction"], str) and entry["correction"]
    text = md_path.read_text(encoding="utf-8")
    for r in results:
        assert f"## {r.id}" in text
    assert "$$" in text
    # files are written whole: no temporary leftovers in the directory
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [
        "proof_report.json",
        "proof_report.md",
    ]


def test_write_report_rejects_a_file_as_out_dir(tmp_path):
    f = tmp_path / "not_a_dir"
    f.write_text("x", encoding="utf-8")
    with pytest.raises(ParameterError, match="exists and is not a directory"):
        report.write_report(f, results=())


@pytest.mark.slow
def test_summary_lines(results):
    lines = report.summary_lines(results)
    assert len(lines) == len(results) + 1
    assert lines[0].startswith("holds-with-correction  link_energy_rate")
    assert lines[-1] == "23 checks: 14 hold, 7 hold with correction, 2 fail"


def test_check_result_validates_status():
    with pytest.raises(ValueError, match="status must be one of"):
        CheckResult("x", (1,), "maybe", "", "", None, "")
    with pytest.raises(ValueError, match="correction is required"):
        CheckResult("x", (1,), "fails", "", "", None, "")


def test_derivation_does_not_import_flexdesign():
    import subprocess
    import sys

    # the theory layer loads nothing of the numeric package but its (empty) parent package
    code = ("import sys, flexdesign.derivation.report; "
            "print(sorted(m for m in sys.modules if m.startswith('flexdesign.') "
            "and not m.startswith('flexdesign.derivation')))")
    proc = subprocess.run([sys.executable, "-c", code], cwd=report.__file__.rsplit("/", 2)[0],
                          capture_output=True, text=True, check=True)
    assert proc.stdout.strip() == "[]"


@pytest.mark.slow
def test_the_readme_says_what_verify_says(results):
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text(encoding="utf-8")
    section = readme.split("## Corrections to the paper", 1)[1].split("\n## ", 1)[0]
    count = {s: sum(r.status == s for r in results) for s in STATUSES}
    stated = (f"checks {len(results)} steps of the derivation and the proof: **{count['holds']} "
              f"hold**, **{count['holds-with-correction']} hold with\ncorrection**")
    assert stated in section
    assert f"**{count['fails']} fail**" in section
    for r in results:  # every failing check is named and explained there
        assert r.status != "fails" or f"`{r.id}`" in section, r.id
    # the corrections: the two that change the model or the law, and the other five by equation
    fixed = [r for r in results if r.status == "holds-with-correction"]
    words = ("no", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine")
    assert section.count("\n- ") == 2 and f"The other {words[len(fixed) - 2]}:" in section
