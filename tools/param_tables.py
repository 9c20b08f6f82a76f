#!/usr/bin/env python3
"""Print the README's parameter tables (Markdown) from the dataclasses, the one source of truth."""

import math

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
    print(f"**{title}**\n")
    print("| key | default | unit | meaning |")
    print("|---|---|---|---|")
    for cls, prefix in groups:
        for row in rows(cls, prefix):
            print(row)
    print()


table("Robot (`config/robot.yaml`, `wmr params`)",
      [(ChassisParams, "chassis"), (MotorParams, "motor")])
table("Controllers and simulation", [(cls, name) for name, cls in CONTROLLER_GROUPS.items()])
print("**Paths** (`path.*`, for the chosen `--trajectory`)\n")
print("| trajectory | keys (default) |")
print("|---|---|")
for name, cls in PATHS.items():
    keys = ", ".join(f"`path.{f.name}` ({f.default:g} {spec_of(f).unit})"
                     for f in numeric_fields(cls))
    print(f"| `{name}` | {keys} |")
