"""The paper's Section IV reproduced (``wmr paper``): its experiments with its gains and start,
its figures (Fig. 5-9), each of its claims measured and judged, and what the printed equations
that docs/errata.md corrects would have done.

``experiments`` runs the closed loop (``sim.loop``); ``claims`` and ``errata`` measure; ``figures``
draws; ``report`` writes the Markdown and JSON report. Nothing here reads argv or prints.
"""
