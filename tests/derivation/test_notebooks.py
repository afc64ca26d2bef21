"""Execute the derivation notebooks (jupytext percent format) so they never rot."""

from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # the quick subset is -m "not slow"

jupytext = pytest.importorskip("jupytext")
nbclient = pytest.importorskip("nbclient")

REPO = Path(__file__).resolve().parents[2]
NOTEBOOKS = sorted((REPO / "notebooks").glob("[0-9][0-9]_*.py"))
TIMEOUT_S = 240


def test_notebooks_exist():
    names = [p.name for p in NOTEBOOKS]
    assert names == ["01_beam_derivation.py", "02_proof_check.py"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_executes(path):
    nb = jupytext.read(path)
    client = nbclient.NotebookClient(
        nb,
        kernel_name="python3",
        timeout=TIMEOUT_S,
        resources={"metadata": {"path": str(REPO)}},
    )
    client.execute()
    outputs = [o for cell in nb.cells if cell.cell_type == "code" for o in cell.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    # equations are rendered as LaTeX
    assert any("text/latex" in o.get("data", {}) for o in outputs)
    # and the verdicts the notebook prints are the right ones
    printed = "".join(o.get("text", "") for o in outputs if o.get("output_type") == "stream")
    for line in EXPECTED_LINES[path.stem]:
        assert line in printed, f"{path.name} does not print {line!r}"
    # and the results display themselves (their _repr_html_: the verdict first)
    html = "".join(o.get("data", {}).get("text/html", "") for o in outputs)
    for text in EXPECTED_HTML[path.stem]:
        assert text in html, f"{path.name} does not display {text!r}"


#: Lines each notebook must print, typed here: the verdicts of the checks (from the paper's
#: analysis: (23) has the wrong sign, (4)-(5) swap w'' and w''', the asymptotic conclusion and the
#: residual set (40) do not follow) and roots against published tables.
EXPECTED_LINES = {
    "01_beam_derivation": [
        "holds-with-correction",                         # energy rate, swapped (4)-(5)
        "mu=0.0, eta=0.0: 1.87510, 4.69409, 7.85476",    # clamped-free, Blevins Table 8-1
        "mu=1.0, eta=0.0: 1.24792, 4.03114",             # unit tip-mass ratio, Laura et al. 1974
        "pinned-free: (3.9266",                          # tan = tanh, Blevins Table 8-1
    ],
    "02_proof_check": [
        "reference_acceleration_18 -> holds |",
        "sliding_dynamics_19 -> holds |",
        "lyapunov_derivative_27 -> holds\n",
        "adaptation_law_23 -> holds-with-correction |",
        "sigma = -1",
        "adaptation_laws_31_33 -> holds |",
        "residual_set_40 -> fails\n",
        "fails                  asymptotic_conclusion",
        "holds-with-correction  adaptation_law_23",
        "23 checks: 14 hold, 7 hold with correction, 2 fail",
    ],
}

#: What each notebook's displayed results show (HTML), typed here from the same verdicts.
EXPECTED_HTML = {
    "01_beam_derivation": ["<strong>check clamped_modal_identities</strong>",
                           '<span class="badge">PASS</span> clamped_modal_identities'],
    "02_proof_check": ["<strong>ProofReport</strong>",
                       '<span class="badge">FAIL</span> residual_set_40 (eq. 39, 40): fails',
                       '<span class="badge">FAIL</span> asymptotic_conclusion (eq. 26, 36): fails',
                       "<strong>CheckResult</strong>",
                       '<span class="badge">FAIL</span> stability check at N = 3 assumed modes (fixed N'],
}
