"""The paper's Figure 3 and what its text claims about it, checked on a reproduction.

Erfanian & Kabganian (2009), "Experimental results": Figure 3 shows the experiment on the rig,
six panels (:data:`PANELS`, the paper's caption), and the text states what they show.  The
paper's figure itself is not shipped (only its caption survives in the text copy); what a
reproduction can show beside its own panels (``figure3.png``, :func:`flexdesign.plots.figure3_plot`)
is the caption and the statements, each turned into a rule on ``metrics.json`` of
``flexdesign reproduce`` (the paper's law and its two baselines on the same arm): :data:`CLAIMS`,
:func:`claim_verdicts`.  A rule compares the paper's law with a baseline or with itself, so it
needs no threshold of its own.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

__all__ = ["PANELS", "CLAIMS", "Claim", "ClaimVerdict", "claim_verdicts"]

#: The panels of the paper's Figure 3, with the paper's caption of each.
PANELS: tuple[tuple[str, str], ...] = (
    ("a", "Trajectory tracking"),
    ("b", "Tracking error"),
    ("c", "Control signal"),
    ("d", "Bending curvature of the flexible link"),
    ("e", "Estimation of frictional parameters"),
    ("f", "Estimation of dynamical parameters"),
)


@dataclass(frozen=True)
class Claim:
    """A statement of the paper's text about Figure 3 and the rule that checks it on a
    reproduction's ``metrics.json``.

    ``verdict(controllers)`` gets ``metrics.json``'s ``controllers`` and returns (holds, the
    figures compared, as text); None when the reproduction lacks what it needs.
    """

    panels: str
    statement: str
    rule: str
    verdict: Callable[[Mapping[str, Any]], tuple[bool, str] | None]


@dataclass(frozen=True)
class ClaimVerdict:
    """A claim and its verdict on one reproduction (``holds`` None: not decidable there)."""

    claim: Claim
    holds: bool | None
    figures: str


def _last(controllers: Mapping[str, Any], law: str, metric: str) -> float | None:
    values = controllers.get(law, {}).get(metric)
    values = values if isinstance(values, list) else [values]
    known = [v for v in values if isinstance(v, (int, float))]
    return known[-1] if known else None


def _less(a: tuple[str, str, str], b: tuple[str, str, str], unit: str):
    """Rule: the value ``a`` (law, metric, what) is below ``b``."""
    def verdict(controllers: Mapping[str, Any]) -> tuple[bool, str] | None:
        x, y = _last(controllers, a[0], a[1]), _last(controllers, b[0], b[1])
        if x is None or y is None:
            return None
        return x < y, f"{a[2]} {x:.4g} {unit}, {b[2]} {y:.4g} {unit}"
    return verdict


def _reduces(controllers: Mapping[str, Any]) -> tuple[bool, str] | None:
    values = [v for v in controllers.get("adaptive", {}).get("dwell_error_final_rad") or []
              if isinstance(v, (int, float))]
    if len(values) < 2:
        return None
    return values[-1] < values[0], (f"first dwell {values[0]:.4g} rad, last dwell "
                                    f"{values[-1]:.4g} rad")


def _bounded(controllers: Mapping[str, Any]) -> tuple[bool, str] | None:
    estimates = controllers.get("adaptive", {}).get("final_estimates")
    if not estimates:
        return None
    ok = all(isinstance(v, (int, float)) and math.isfinite(v) for v in estimates.values())
    return ok, ", ".join(f"{k} {v:.4g}" if isinstance(v, (int, float)) else f"{k} {v}"
                         for k, v in estimates.items())


#: The text's statements about Figure 3, in its order, each with its rule.
CLAIMS: tuple[Claim, ...] = (
    Claim("b", "the tracking error reduces eventually, as the feed-forward terms adapt",
          "the paper's law's |e| at the end of the last dwell is below that at the end of the first",
          _reduces),
    Claim("b", "the large steady-state tracking error of an uncompensated arm is eliminated",
          "the paper's law's |e| at the end of the last dwell is below that of the same law "
          "without friction compensation",
          _less(("adaptive", "dwell_error_final_rad", "with compensation"),
                ("no_friction_compensation", "dwell_error_final_rad", "without"), "rad")),
    Claim("c", "the filter (24) attenuates the noise: fewer high-frequency harmonics in the "
               "control signal",
          "RMS of the paper's law's u above the high-frequency cut-off is below that of the same "
          "law without the filter",
          _less(("adaptive", "control_hf_rms_V", "filtered"),
                ("unfiltered", "control_hf_rms_V", "unfiltered"), "V")),
    Claim("e, f", "all estimated parameters are bounded",
          "every estimate of the paper's law is finite at the end of the run", _bounded),
)


def claim_verdicts(metrics: Mapping[str, Any]) -> list[ClaimVerdict]:
    """Every claim of :data:`CLAIMS` decided on a reproduction's ``metrics.json``."""
    controllers = metrics.get("controllers", {})
    out = []
    for claim in CLAIMS:
        found = claim.verdict(controllers)
        out.append(ClaimVerdict(claim, None, "not in this folder's runs") if found is None
                   else ClaimVerdict(claim, *found))
    return out
