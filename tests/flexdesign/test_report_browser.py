"""Issue 30, item 2: every kind of ``report.html`` opened in a real browser (headless Chromium):
no console error, no broken image, every section there and reachable from the page's navigation;
a full-page screenshot of each is kept as a test artifact.

The screenshots go to ``$FLEXDESIGN_ARTIFACTS/report-screenshots/``: ``<kind>.png`` the whole page,
``<kind>-top.png`` what a 1280 x 900 window shows first (pytest's temporary folder without the
variable; the path is printed in the test's output).  ``docs/report_run.png`` and
``docs/report_compare.png``, which the README shows, are ``run-top.png`` and ``compare-top.png``.

One browser for the module, one page per kind; the result folders are written once, by the
commands themselves, with small settings (short runs, few draws, a tiny search).
"""

from __future__ import annotations

import json
import os
import struct
from pathlib import Path

import numpy as np
import pytest
from browser import Browser, chromium
from htmlparts import Html

from flexdesign.cli import main
from flexdesign.htmlreport import KINDS, REPORT, folder_kind

pytestmark = pytest.mark.slow  # runs every command once, and a browser

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
#: Where a CI run keeps its artifacts (the screenshots land in report-screenshots/ under it).
ARTIFACTS_ENV = "FLEXDESIGN_ARTIFACTS"

#: A tiny tuning search (two gains, one scenario, six gain sets of 3 s runs).
TUNE_SPEC = """budget = 6
population = 3
seed = 3
duration = 3.0
[variables.controller.k_m]
low = 0.01
[variables.controller.K_r]
low = 0.05
high = 20.0
[objective.weights]
dwell_error_max_rad = 1.0
[scenarios]
runs = 1
seed = 4
validation = 1
finalists = 1
[scenarios.plant.F_C]
distribution = "uniform"
relative = true
low = 0.7
high = 0.8
"""


def _identify_args(tmp: Path) -> list[str]:
    """A 3 s synthetic rig log of the examples' arm on a square wave, and the identification of
    its Coulomb friction from it."""
    from flexdesign.analysis.identify import synthetic_log
    from flexdesign.params import load_params
    from flexdesign.rig import write_log

    arm = load_params(EXAMPLES / "identify" / "arm.toml")
    t = np.arange(3000) * arm.sensors.period
    u = 8.0 * np.sign(np.sin(2 * np.pi * 0.5 * t)) + np.sin(2 * np.pi * 7.0 * t)
    log = synthetic_log(arm, t, u, seed=11, name="rig")
    path = write_log(tmp / "rig.csv", t=log.t, u=log.u, theta=log.theta, gauge=log.gauge)[0]
    return ["--config", str(EXAMPLES / "identify" / "arm.toml"), "--data", str(path),
            "--estimate", "plant.F_C"]


@pytest.fixture(scope="module")
def folders(tmp_path_factory) -> dict[str, Path]:
    """One result folder per kind of report, written by its command."""
    tmp = tmp_path_factory.mktemp("reports")
    (tmp / "tune.toml").write_text(TUNE_SPEC)
    commands = {
        "run": ["run"],                                              # the default run: 30 s
        "reproduce": ["reproduce", "--duration", "6"],
        "check": ["check"],
        "analyze": ["analyze"],
        "robustness": ["robustness", "--uncertainty", str(EXAMPLES / "uncertainty.toml"),
                       "--runs", "3", "--duration", "3"],
        "tune": ["tune", "--spec", str(tmp / "tune.toml")],
        "compare": ["compare", "--laws", f"pd_strain,lqg,{EXAMPLES / 'tuned_gains.toml'}",
                    "--duration", "6"],
        "identify": ["identify", *_identify_args(tmp)],
        "verify": ["verify"],
    }
    out = {}
    for kind, args in commands.items():
        folder = tmp / kind
        code = main([*args, "--out", str(folder)])
        assert code in (0, 1), (kind, code)                  # 1: checked and failed (the paper)
        assert folder_kind(folder).name == kind and (folder / REPORT).is_file()
        out[kind] = folder
    return out


@pytest.fixture(scope="module")
def browser():
    if chromium() is None:
        pytest.skip("chromium is not installed (.ci/run installs Debian's chromium)")
    with Browser() as b:
        yield b


@pytest.fixture(scope="module")
def shots(tmp_path_factory) -> Path:
    root = os.environ.get(ARTIFACTS_ENV)
    folder = (Path(root) if root else tmp_path_factory.mktemp("artifacts")) / "report-screenshots"
    folder.mkdir(parents=True, exist_ok=True)
    return folder


#: The sections each kind of page must have (their ids), besides the verdicts first and how it was
#: run last.
SECTIONS = {
    "run": {"metrics", "figures", "settings"},
    "reproduce": {"figure-3", "metrics", "figures", "settings"},
    "check": {"convergence-in-the-number-of-modes"},
    "analyze": {"convergence-in-the-number-of-modes", "figures", "details"},
    "robustness": {"figures", "details"},
    "tune": {"figures", "details"},
    "compare": {"the-laws-side-by-side", "details"},
    "identify": {"figures", "details"},
    "verify": {"the-checks"},
}


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path}: not a PNG"
    return struct.unpack(">II", data[16:24])


def test_the_browser_check_sees_console_errors_broken_images_and_sections(browser, tmp_path):
    """The checker itself: a page with a broken image, a missing file and a console error."""
    page = tmp_path / "bad.html"
    page.write_text('<!DOCTYPE html><html><head><title>bad</title></head><body>'
                    '<section id="verdict"><h2>Verdict</h2></section>'
                    '<img src="data:image/png;base64,AAAA" alt="truncated">'
                    '<img src="missing.png" alt="missing">'
                    '<script>console.error("boom")</script></body></html>')
    got = browser.open(page)
    assert "console: boom" in got.errors
    assert any("missing.png" in e and "ERR_FILE_NOT_FOUND" in e for e in got.errors)
    assert [i["alt"] for i in got.broken_images] == ["truncated", "missing"]
    assert [(s["id"], s["heading"], s["body"]) for s in got.sections] == [("verdict", "Verdict", 0)]


def test_every_kind_of_folder_is_covered():
    assert {k.name for k in KINDS} == {"run", "reproduce", "check", "analyze", "robustness", "tune",
                                       "compare", "identify", "verify"}


@pytest.mark.parametrize("kind", [k.name for k in KINDS])
def test_each_kind_of_report_opens_cleanly_in_chromium(kind, folders, browser, shots):
    folder = folders[kind]
    html = (folder / REPORT).read_text("utf-8")
    parsed = Html(html)
    shot = shots / f"{kind}.png"
    page = browser.open(folder / REPORT, screenshot=shot, window=shots / f"{kind}-top.png")
    print(f"screenshot of the {kind} report: {shot} (its top: {kind}-top.png)")
    assert page.errors == []
    assert page.broken_images == []
    # every image the page embeds was decoded, at its figure's size, with an alt text
    assert len(page.images) == len(parsed.images) and all(i["alt"].strip() for i in page.images)
    pngs = sorted(folder.glob("*.png"))
    assert len(page.images) >= (1 if pngs else 0)
    # the sections: the verdicts first, how it was run last, each one in the navigation
    ids = [s["id"] for s in page.sections]
    assert ids[0] in ("verdict", "verdicts") and ids[-1] == "run-details"
    assert page.sections[0]["heading"].startswith(("Verdict", "Verdicts"))
    assert SECTIONS[kind] <= set(ids), SECTIONS[kind] - set(ids)
    assert all(s["shown"] and s["body"] > 0 for s in page.sections), page.sections  # none empty
    nav = [href[1:] for href in page.links if href.startswith("#")]
    assert nav == ids
    assert page.title == folder_kind(folder).title
    # the files the page lists are the folder's (links that resolve)
    for href in page.links:
        if not href.startswith(("#", "file:")) and "/" not in href:
            assert (folder / href).exists(), href
    width, height = _png_size(shot)
    assert width >= 1280 and height > 900                  # the whole page, not the window
    assert shot.stat().st_size > 20_000                    # drawn, not blank
    assert _png_size(shots / f"{kind}-top.png") == (1280, 900)


def test_the_pages_name_the_command_and_the_verdicts_of_their_json(folders):
    """What the screenshots show, in the text: the command line, and on the compare page each
    law's check verdict from compare.json."""
    for kind, folder in folders.items():
        prov = json.loads((folder / "provenance.json").read_text())
        assert prov["command"].startswith(f"flexdesign {kind}"), kind
    compare = json.loads((folders["compare"] / "compare.json").read_text())
    page = Html((folders["compare"] / REPORT).read_text("utf-8"))
    assert [cls for cls, _ in page.verdicts] == [
        "pass" if row["check_passed"] else "fail" for row in compare["laws"]]
