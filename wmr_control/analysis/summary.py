"""A sweep's summary: how many runs finished, the best and worst run of one metric, and the
percentiles of every metric over the finished runs (``wmr sweep``'s ``--summary``)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

PERCENTILES = (0, 5, 25, 50, 75, 95, 100)


def summary(rows: Sequence[Mapping[str, Any]], varied: Sequence[str], metric: str,
            metrics: Sequence[str]) -> dict[str, Any]:
    """Runs, how many diverged, the best and worst run of ``metric`` (lowest is best) with
    its values, and the percentiles of each of ``metrics`` over the runs that finished."""
    ok = [r for r in rows if r.get("status") == "ok"]
    doc: dict[str, Any] = {"runs": len(rows), "ok": len(ok), "diverged": len(rows) - len(ok),
                           "metric": metric}
    if not ok:
        return doc
    best = min(ok, key=lambda r: r[metric])
    worst = max(ok, key=lambda r: r[metric])
    pick = ("run", *varied, metric)
    doc["best"] = {k: best[k] for k in pick}
    doc["worst"] = {k: worst[k] for k in pick}
    doc["percentiles"] = {
        m: {f"p{q}": float(np.percentile([r[m] for r in ok], q)) for q in PERCENTILES}
        for m in metrics if all(isinstance(r.get(m), (int, float)) for r in ok)}
    return doc


def format_summary(doc: Mapping[str, Any]) -> str:
    lines = [f"{doc['runs']} runs, {doc['ok']} finished, {doc['diverged']} diverged"]
    metric = doc["metric"]
    for which in ("best", "worst"):
        if which in doc:
            r = doc[which]
            values = ", ".join(f"{k} = {v:.6g}" for k, v in r.items() if k not in ("run", metric))
            lines.append(f"{which:<5}  run {r['run']}: {metric} = {r[metric]:.6g} ({values})")
    if "percentiles" in doc and metric in doc["percentiles"]:
        p = doc["percentiles"][metric]
        lines.append(f"{metric} percentiles: " + ", ".join(f"{k} {v:.4g}" for k, v in p.items()))
    return "\n".join(lines)
