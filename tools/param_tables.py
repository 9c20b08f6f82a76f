#!/usr/bin/env python3
"""The docs' parameter tables (Markdown) from the dataclasses, the one source of truth.

``param_tables.py`` prints them; ``param_tables.py --update`` rewrites each block between its
``<!-- NAME:begin -->`` and ``<!-- NAME:end -->`` markers in the page where it lives (``PAGES``:
``params`` in docs/parameters.md, ``nodes`` in docs/nodes.md); ``param_tables.py --update
PAGE...`` rewrites the blocks those pages hold.
"""

import math
import sys
from pathlib import Path

from wmr_control.base.spec import numeric_fields, spec_of
from wmr_control.model.robot import ChassisParams, ContactParams, MotorParams
from wmr_control.paths.reference import PATHS
from wmr_control.sim.config import CONTROLLER_GROUPS


def rows(cls, prefix):
    for f in numeric_fields(cls):
        spec = spec_of(f)
        unset = isinstance(f.default, float) and math.isnan(f.default)
        shown = "path start" if unset else f"{f.default:g}"
        meaning = spec.description.replace("|", "\\|")
        yield f"| `{prefix}.{f.name}` | {shown} | {spec.unit} | {meaning} |"


def table(title, groups):
    lines = [f"**{title}**", "", "| key | default | unit | meaning |", "|---|---|---|---|"]
    for cls, prefix in groups:
        lines.extend(rows(cls, prefix))
    return lines + [""]


def node_tables() -> list[str]:
    from wmr_control.nodes import (
        carrot,
        diff_drive,
        fbl_controller,
        foxglove_bridge,
        pid_controller,
        sim_plant,
    )
    from wmr_control.nodes import markers as marker_node
    from wmr_control.nodes.parameters import ROBOT_GROUPS

    lines = []
    for name, module in (("sim_plant", sim_plant), ("carrot", carrot),
                         ("fbl_controller", fbl_controller), ("pid_controller", pid_controller),
                         ("markers", marker_node), ("diff_drive", diff_drive),
                         ("foxglove_bridge", foxglove_bridge)):
        groups = list(module.GROUPS.values())
        robot = any(g in ROBOT_GROUPS.values() for g in groups)
        title = f"`{name}`" + (" (and the robot set `chassis.*`, `motor.*`)" if robot else "")
        lines += [f"**{title}**", "", "| parameter | default | unit | meaning |",
                  "|---|---|---|---|"]
        for cls in groups:
            if cls in ROBOT_GROUPS.values():
                continue
            for f in numeric_fields(cls):
                spec = spec_of(f)
                meaning = spec.description.replace("|", "\\|")
                lines.append(f"| `{cls.key(f.name)}` | {f.default:g} | {spec.unit} | {meaning} |")
        for pname, extra in module.EXTRAS.items():
            default = str(extra.default).lower() if isinstance(extra.default, bool) else (
                f"`[{', '.join(f'{x:g}' for x in extra.default)}]`"
                if isinstance(extra.default, tuple) else f"`{extra.default}`")
            lines.append(f"| `{pname}` | {default} | | {extra.description} |")
        convention = getattr(module, "CONVENTION", None)
        for alias, ours in (convention.aliases.items() if convention else ()):
            lines.append(f"| `{alias}` | = `{ours}` | | {convention.name} name of `{ours}` "
                         "(one parameter: both always hold the same value) |")
        lines.append("")
    return lines


def tables() -> str:
    lines = table("Robot (`config/robot.yaml`, `wmr params`)",
                  [(ChassisParams, "chassis"), (MotorParams, "motor"),
                   (ContactParams, "contact")])
    lines += table("Controllers and simulation",
                   [(cls, name) for name, cls in CONTROLLER_GROUPS.items()])
    lines += ["**Paths** (`<trajectory>.*`, e.g. `lemniscate.size`)", "",
              "| trajectory | keys (default) |", "|---|---|"]
    for name, cls in PATHS.items():
        keys = ", ".join(f"`{name}.{f.name}` ({f.default:g} {spec_of(f).unit})"
                         for f in numeric_fields(cls))
        lines.append(f"| `{name}` | {keys} |")
    return "\n".join(lines) + "\n"


def all_node_tables() -> str:
    return "\n".join(node_tables())


BLOCKS = {"params": tables, "nodes": all_node_tables}
REPO = Path(__file__).resolve().parents[1]
PAGES = {"params": "docs/parameters.md", "nodes": "docs/nodes.md"}  # where each block lives


def markers(block: str) -> tuple[str, str]:
    return f"<!-- {block}:begin -->\n", f"<!-- {block}:end -->"


def update(page: Path) -> list[str]:
    """Rewrite the blocks ``page`` holds; return their names (none is an error)."""
    text = page.read_text()
    found = []
    for block, render in BLOCKS.items():
        begin, end = markers(block)
        if begin not in text:
            continue
        head, rest = text.split(begin, 1)
        _, tail = rest.split(end, 1)
        text = head + begin + render() + end + tail
        found.append(block)
    if not found:
        raise SystemExit(f"{page}: no <!-- NAME:begin --> marker of {', '.join(BLOCKS)}")
    page.write_text(text)
    return found


if __name__ == "__main__":
    if sys.argv[1:2] == ["--update"]:
        for page in sys.argv[2:] or sorted({REPO / p for p in PAGES.values()}):
            update(Path(page))
    else:
        sys.stdout.write(tables() + "\n" + all_node_tables())
