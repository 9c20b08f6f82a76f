"""``wmr paper``'s report: every claim and erratum measured, as Markdown and JSON, with the
figures; the same bytes for the same runs (no dates, no timings, fixed number formats)."""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from wmr_control.paper import figures
from wmr_control.paper.claims import COVERED_M, TURN_MARGIN_S, Claim, Quantity, all_claims
from wmr_control.paper.errata import Demo, all_demos
from wmr_control.paper.experiments import FIG5_PATHS, STARTS, Experiments


@dataclass(frozen=True)
class Report:
    """The measured claims and errata, and the settings they were measured with."""

    claims: list[Claim]
    demos: list[Demo]
    settings: dict[str, Any]


def build(ex: Experiments) -> Report:
    """Run every experiment the claims and errata need (each once) and measure them."""
    claims = all_claims(ex)
    demos = all_demos(ex)
    config = ex.run("mixed").config
    f, p = config.fbl, config.pid
    settings = {
        "gains": {"K_l": f.k_l, "K_theta": f.k_theta},
        "rho_m": f.rho, "outer_rate_hz": f.rate, "inner_period_s": p.period,
        "pid": {"kp": p.kp, "ki": p.ki, "kd": p.kd},
        "wheel_speed_limit_rad_s": f.wheel_speed_limit,
        "plant": "dynamic (eq. 1-6 with the errata's corrections)",
        "starts": {s.key: s.label for s in STARTS},
        "margins": {"tracked_m": f.rho, "turn_margin_s": TURN_MARGIN_S,
                    "covered_m": COVERED_M},
    }
    return Report(claims, demos, settings)


def figure_makers(ex: Experiments) -> dict[str, Callable[[], Any]]:
    """File name -> a function drawing it, for Fig. 5-9 from both starts."""
    makers: dict[str, Callable[[], Any]] = {}
    for start in STARTS:
        def runs(path: str, start=start) -> Any:
            return ex.run(path, start)
        makers[f"fig5_{start.key}.png"] = (
            lambda start=start: figures.fig5([ex.run(p, start) for p in FIG5_PATHS]))
        makers[f"fig6_{start.key}.png"] = lambda runs=runs: figures.fig6(runs("mixed"))
        makers[f"fig7_{start.key}.png"] = lambda runs=runs: figures.fig7(runs("mixed"))
        makers[f"fig8_{start.key}.png"] = lambda runs=runs: figures.fig8(runs("lemniscate"))
        makers[f"fig9_{start.key}.png"] = lambda runs=runs: figures.fig9(runs("lemniscate"))
    return makers


def files(report: Report, ex: Experiments,
          progress: Callable[[str], None] | None = None) -> dict[str, bytes]:
    """File name -> contents: the figures, ``report.md`` and ``report.json`` (``progress`` is
    called with each name as it is drawn)."""
    out: dict[str, bytes] = {}
    for name, make in figure_makers(ex).items():
        out[name] = figures.png_bytes(make())
        if progress is not None:
            progress(name)
    out["report.md"] = markdown(report).encode()
    out["report.json"] = as_json(report).encode()
    return out


# Markdown -------------------------------------------------------------------------------------


def _number(value: float) -> str:
    if not math.isfinite(value):
        return "—"
    if value == 0.0:
        return "0"
    return f"{value:.4g}"


def _table(quantities: Sequence[Quantity]) -> list[str]:
    columns: list[str] = []
    for q in quantities:
        columns += [c for c in q.values if c not in columns]
    lines = ["| quantity | unit | " + " | ".join(columns) + " |",
             "|---|---|" + "---|" * len(columns)]
    for q in quantities:
        cells = [_number(q.values[c]) if c in q.values else "" for c in columns]
        name = q.name.replace("|", "\\|")  # a bar would end the cell
        lines.append(f"| {name} | {q.unit} | " + " | ".join(cells) + " |")
    return lines


def markdown(report: Report) -> str:
    s = report.settings
    lines = [
        "# The paper's Section IV, claim by claim",
        "",
        "Written by `wmr paper` (do not edit: run it again). Each claim of the paper's Section "
        "IV is quoted, tested by a measured quantity against a stated margin, and judged, with "
        "its cause; then each erratum that can be simulated is run as printed next to its "
        "correction. The paper has no data: the figures are this package's runs.",
        "",
        f"Settings: the full dynamic plant (eq. 1-6, corrected), `K_l = {s['gains']['K_l']:g}`, "
        f"`K_theta = {s['gains']['K_theta']:g}`, `rho = {s['rho_m']:g} m`, outer loop at "
        f"{s['outer_rate_hz']:g} Hz, PID every {s['inner_period_s']:g} s (kp {s['pid']['kp']:g}, "
        f"ki {s['pid']['ki']:g}, kd {s['pid']['kd']:g}), wheel speeds within "
        f"{s['wheel_speed_limit_rad_s']:g} rad/s. Two starts:",
        "",
        *[f"- `{key}`: {label}" for key, label in s["starts"].items()],
        "",
        "## Verdicts",
        "",
        "| claim | figure | the paper says | verdict |",
        "|---|---|---|---|",
        *[f"| {c.number} | {c.figure} | \"{c.quote}\" | **{c.verdict}** |"
          for c in report.claims],
        "",
    ]
    for c in report.claims:
        lines += [f"## Claim {c.number} ({c.figure}): {c.verdict}", "", f"> \"{c.quote}\"", "",
                  f"**Test.** {c.test}.", "", *_table(c.quantities), "",
                  f"**Verdict: {c.verdict}.** {c.cause}", ""]
        lines += [f"![{name}]({name})" for name in c.figures] + [""]
    lines += ["## The errata, simulated", "",
              "Each printed equation below is put back in the one implementation of its block "
              "(`base.as_printed.AsPrinted`, reachable from `wmr paper` only) and run next to "
              "the correction (docs/errata.md).", ""]
    for d in report.demos:
        lines += [f"### {d.equation} (`{d.flag}`)", "",
                  f"Printed: `{d.printed}`. Corrected: `{d.corrected}`.", "",
                  f"Experiment: {d.experiment}.", "", *_table(d.quantities), "",
                  d.outcome, ""]
    lines += [
        "Not simulated: the notation (`b` for two lengths), Fig. 2 (missing: the standard "
        "armature model is used), eq. 4's sign of the quadratic terms (a choice of direction "
        "for `h`, not an error), eq. 13's singularities (the regularisation is tested in "
        "`test/test_fbl.py`), eq. 15's discrete gains (a statement of form) and the numbers the "
        "paper does not give (docs/errata.md).",
        ""]
    return "\n".join(lines)


# JSON -----------------------------------------------------------------------------------------


def _json_number(value: float) -> float | None:
    return float(f"{value:.6g}") if math.isfinite(value) else None


def _quantities(quantities: Sequence[Quantity]) -> list[dict[str, Any]]:
    return [{"name": q.name, "unit": q.unit,
             "values": {k: _json_number(v) for k, v in q.values.items()}} for q in quantities]


def as_json(report: Report) -> str:
    data = {
        "settings": report.settings,
        "claims": [{"number": c.number, "figure": c.figure, "quote": c.quote, "test": c.test,
                    "quantities": _quantities(c.quantities), "verdict": c.verdict,
                    "cause": c.cause, "figures": c.figures} for c in report.claims],
        "errata": [{"equation": d.equation, "flag": d.flag, "printed": d.printed,
                    "corrected": d.corrected, "experiment": d.experiment,
                    "quantities": _quantities(d.quantities), "outcome": d.outcome}
                   for d in report.demos],
    }
    return json.dumps(data, indent=2, sort_keys=False) + "\n"
