#!/usr/bin/env python3
"""The README's parameter tables (Markdown) from the dataclasses, the one source of truth.

``param_tables.py`` prints them; ``param_tables.py --update README.md`` rewrites the block
between the ``<!-- params:begin -->`` and ``<!-- params:end -->`` markers.
"""

import math
import sys
from pathlib import Path

from wmr_control.loop import CONTROLLER_GROUPS
from wmr_control.params import ChassisParams, MotorParams, numeric_fields, spec_of
from wmr_control.paths import PATHS


def rows(cls, prefix):
    for f in numeric_fields(cls):
        spec = spec_of(f)
        unset = isinstance(f.default, float) and math.isnan(f.default)
        shown = "path start" if unset else f"{f.default:g}"
        meaning = spec.description.replace("|", "/")
        yield f"| `{prefix}.{f.name}` | {shown} | {spec.unit} | {meaning} |"


def table(title, groups):
    lines = [f"**{title}**", "", "| key | default | unit | meaning |", "|---|---|---|---|"]
    for cls, prefix in groups:
        lines.extend(rows(cls, prefix))
    return lines + [""]


def tables() -> str:
    lines = table("Robot (`config/robot.yaml`, `wmr params`)",
                  [(ChassisParams, "chassis"), (MotorParams, "motor")])
    lines += table("Controllers and simulation",
                   [(cls, name) for name, cls in CONTROLLER_GROUPS.items()])
    lines += ["**Paths** (`<trajectory>.*`, e.g. `lemniscate.size`)", "",
              "| trajectory | keys (default) |", "|---|---|"]
    for name, cls in PATHS.items():
        keys = ", ".join(f"`{name}.{f.name}` ({f.default:g} {spec_of(f).unit})"
                         for f in numeric_fields(cls))
        lines.append(f"| `{name}` | {keys} |")
    return "\n".join(lines) + "\n"


BEGIN, END = "<!-- params:begin -->\n", "<!-- params:end -->"


def update(readme: Path) -> None:
    text = readme.read_text()
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    readme.write_text(head + BEGIN + tables() + END + tail)


if __name__ == "__main__":
    if sys.argv[1:2] == ["--update"]:
        update(Path(sys.argv[2]))
    else:
        sys.stdout.write(tables())
