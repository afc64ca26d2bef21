"""Issue 30, items 1 and 5: ``report.html`` in a result folder, built from its files alone; the
reproduction's page sets the paper's Figure 3 (caption and claims, checked) beside its own."""

from __future__ import annotations

import json
import re
import shutil
from html.parser import HTMLParser
from pathlib import Path

import pytest

from flexdesign.cli import main
from flexdesign.errors import ParameterError
from flexdesign.figure3 import CLAIMS, PANELS, claim_verdicts
from flexdesign.htmlreport import PROVENANCE, REPORT, folder_kind, report_html, write_report
from flexdesign.htmlview import json_tables
from flexdesign.params import assumed_keys, effective_config, load_params


class _Page(HTMLParser):
    """What a test reads of a page: its images (src, alt), section ids, links, and text."""

    def __init__(self, text: str) -> None:
        super().__init__()
        self.images, self.sections, self.links, self.scripts, self.text = [], [], [], 0, []
        self.feed(text)

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            self.images.append((a.get("src", ""), a.get("alt", "")))
        elif tag == "section":
            self.sections.append(a.get("id"))
        elif tag == "a":
            self.links.append(a.get("href", ""))
        elif tag == "script":
            self.scripts += 1

    def handle_data(self, data):
        self.text.append(data)


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("report") / "run"
    assert main(["run", "--duration", "1", "--config", "examples/controllers/pd_strain.toml",
                 "--out", str(out)]) == 0
    return out


# -- the page of a run, written by the command -------------------------------------------------------

def test_a_run_writes_a_self_contained_page_with_its_figures_config_and_command(run_folder):
    text = (run_folder / REPORT).read_text("utf-8")
    page = _Page(text)
    pngs = sorted(p.name for p in run_folder.glob("*.png"))
    assert len(page.images) == len(pngs) >= 1                  # every figure, embedded
    assert all(src.startswith("data:image/png;base64,") and alt.strip() for src, alt in page.images)
    assert all(name in " ".join(alt for _, alt in page.images) for name in pngs)
    assert not re.search(r"""(src|href)=["']?(https?:)?//""", text)   # nothing from the network
    assert page.scripts == 0
    assert page.sections[0] == "verdict" and page.sections[-1] == "run-details"
    prov = json.loads((run_folder / PROVENANCE).read_text())
    assert prov["command"] == ("flexdesign run --duration 1 --config examples/controllers/pd_strain.toml "
                               f"--out {run_folder}")
    assert prov["command"] in text and prov["versions"]["flexdesign"] in text
    rows = {r["key"]: r for r in prov["config"]}
    assert rows["controller.law"] == {"key": "controller.law", "value": "pd_strain", "source": "config",
                                      "assumed": ""}
    assert rows["plant.zeta"]["assumed"].startswith("ASSUMED")
    assert "ASSUMED</span> ASSUMED light structural damping" in text
    # the metrics table: one row per reported metric, its worst value (hand check on one)
    metrics = json.loads((run_folder / "metrics.json").read_text())
    worst = max(metrics["controllers"]["pd_strain"]["move_error_max_rad"])
    assert re.search(rf"<td>move_error_max_rad</td><td>rad</td><td>[^<]*</td><td>{worst:.4g}</td>", text)


def test_the_page_is_rebuilt_from_the_folder_files_by_the_report_command(run_folder, capsys):
    before = (run_folder / REPORT).read_bytes()
    (run_folder / REPORT).unlink()
    assert main(["report", str(run_folder)]) == 0
    assert (run_folder / REPORT).read_bytes() == before        # the same page, from the files only
    assert capsys.readouterr().out.startswith(f"wrote {run_folder / REPORT}")


def test_a_field_a_writer_adds_shows_up_without_a_template_edit(run_folder, tmp_path):
    folder = tmp_path / "old"
    shutil.copytree(run_folder, folder)
    (folder / PROVENANCE).unlink()                           # a folder of an older version
    doc = json.loads((folder / "metrics.json").read_text())
    doc["tip_residual_comparison"] = {"zv": {"residual_m": 0.00123}, "zvd": {"residual_m": 0.00045}}
    (folder / "metrics.json").write_text(json.dumps(doc))
    text = report_html(folder)
    assert "tip_residual_comparison" in text and "0.00123" in text and "0.00045" in text
    assert "not recorded in this folder" in text               # no provenance: said, not invented


def test_json_tables_turn_records_dicts_and_scalars_into_tables():
    tables = json_tables({"a": 1.23456789, "b": [1, 2], "rows": [{"x": 1}, {"x": 2, "y": None}],
                          "by_law": {"lqg": {"pm": 40.0}, "pd": {"pm": 51.3}},
                          "nested": {"n": 3, "deep": {"k": True}}})
    by = {t.caption: t for t in tables}
    assert by["values"].rows == (("a", "1.235"), ("b", "1, 2"))
    assert by["rows"].columns == ("x", "y") and by["rows"].rows == (("1", "none"), ("2", "none"))
    assert by["by_law"].rows == (("lqg", "40"), ("pd", "51.3"))
    assert by["nested"].rows == (("n", "3"),) and by["nested.deep"].rows == (("k", "yes"),)


# -- bad input -------------------------------------------------------------------------------------

def test_report_refuses_what_is_not_a_result_folder_and_writes_nothing(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("x")
    assert main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"flexdesign report: error: {tmp_path}: not a result folder of flexdesign")
    assert "Traceback" not in err and sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]
    assert main(["report", str(tmp_path / "missing")]) == 2
    assert "missing: not a folder" in capsys.readouterr().err
    (tmp_path / "check.json").write_text("{broken")
    with pytest.raises(ParameterError, match=r"check\.json: not readable as JSON"):
        write_report(tmp_path)
    assert not (tmp_path / REPORT).exists()


# -- the configuration's ASSUMED keys --------------------------------------------------------------

def test_assumed_keys_are_the_preset_lines_marked_assumed():
    assumed = assumed_keys()
    assert {"plant.J_p", "plant.zeta", "drive.tau_e", "drive.u_max", "link.E", "link.density"} <= set(assumed)
    assert not {"plant.J_h", "plant.F_C", "link.thickness", "link.f_1"} & set(assumed)  # Table 1, paper
    # a reason continued on the comment line below its key is kept whole
    assert assumed["drive.u_max"].endswith("(its gains ask for 45 V at the start of the first move)")
    with pytest.raises(ParameterError, match="preset: unknown preset 'nope'"):
        assumed_keys("nope")


def test_an_overridden_assumed_key_is_the_config_s_not_assumed(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[plant]\nzeta = 0.02\n")
    rows = {r["key"]: r for r in effective_config(load_params(cfg))}
    assert rows["plant.zeta"] == {"key": "plant.zeta", "value": 0.02, "source": "config", "assumed": ""}
    assert rows["plant.J_p"]["source"] == "preset" and rows["plant.J_p"]["assumed"]
    assert rows["plant.J_h"] == {"key": "plant.J_h", "value": 0.28, "source": "preset", "assumed": ""}


# -- item 5: the paper's Figure 3 beside the reproduction -------------------------------------------

def _metrics(first: float, last: float, last_nfc: float, hf: float, hf_unfiltered: float) -> dict:
    return {"controllers": {
        "adaptive": {"dwell_error_final_rad": [first, 0.5, last], "control_hf_rms_V": hf,
                     "final_estimates": {"J_h": 0.2, "F_C": 5.0}},
        "no_friction_compensation": {"dwell_error_final_rad": [0.3, 0.3, last_nfc]},
        "unfiltered": {"control_hf_rms_V": hf_unfiltered}}}


def test_the_figure3_claims_follow_their_rules():
    holds = [v.holds for v in claim_verdicts(_metrics(0.2, 0.01, 0.1, 0.5, 1.0))]
    assert holds == [True, True, True, True]
    fails = claim_verdicts(_metrics(0.01, 0.2, 0.1, 1.0, 0.5))
    assert [v.holds for v in fails] == [False, False, False, True]
    assert fails[1].figures == "with compensation 0.2 rad, without 0.1 rad"
    partial = claim_verdicts({"controllers": {"adaptive": {"dwell_error_final_rad": [0.2, 0.1]}}})
    assert [v.holds for v in partial] == [True, None, None, None]      # no baselines: undecided
    assert len(CLAIMS) == 4 and [k for k, _ in PANELS] == list("abcdef")


@pytest.mark.slow  # the paper's three laws, 6 s each (~5 s CPU with the loops compiled)
def test_the_reproduction_page_shows_figure3_and_the_verdicts_first(tmp_path):
    out = tmp_path / "reproduce"
    assert main(["reproduce", "--duration", "6", "--out", str(out)]) == 0   # two dwells
    assert folder_kind(out).name == "reproduce"
    text = (out / REPORT).read_text("utf-8")
    page = _Page(text)
    assert page.sections[:2] == ["verdicts", "figure-3"]
    metrics = json.loads((out / "metrics.json").read_text())
    for v in claim_verdicts(metrics):                            # every claim, decided, on top
        assert v.holds is not None and v.claim.statement in text.split('id="figure-3"')[0]
    figure3 = text.split('id="figure-3"')[1].split("</section>")[0]
    assert all(caption in figure3 for _, caption in PANELS)     # the paper's caption, panel by panel
    assert re.search(r'<img src="data:image/png;base64,[^"]+" alt="The reproduction in the layout of '
                     r"the paper&#39;s Figure 3[^\"]*\(figure3\.png\)", figure3)
