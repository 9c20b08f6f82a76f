"""Argument types and rules shared by the ``wmr`` subcommands and the ``record`` / ``replay``
executables: one-line usage errors (exit 2), finite numbers within bounds, seeds, ``--set
KEY=VALUE`` and ``--params-file`` values, and the refusal of options that would do nothing.
Nothing heavier than argparse is imported until a value is read (``wmr --help`` at once)."""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from typing import Any, NoReturn


class OneLineParser(argparse.ArgumentParser):
    """argparse with its usage errors in one line (``wmr: error: ...``, exit status 2), like
    every other error of the command; ``--help`` still shows the usage."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog.split()[0]}: error: {message} (see {self.prog} --help)\n")


def finite_number(minimum: float | None = None, maximum: float | None = None,
                  exclusive_minimum: bool = False) -> Any:
    """An argparse type: a finite float within the bounds, else one clear line."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
        if minimum is not None and (value <= minimum if exclusive_minimum else value < minimum):
            raise argparse.ArgumentTypeError(
                f"must be {'>' if exclusive_minimum else '>='} {minimum:g}, got {text}")
        if maximum is not None and value > maximum:
            raise argparse.ArgumentTypeError(f"must be <= {maximum:g}, got {text}")
        return value
    return parse


class CliError(ValueError):
    """A user error: printed as one line, exit status 2 (a ValueError, so it is one line also
    when raised from a module that imported a second copy of this one: ``python -m``)."""


def assignments(items: Sequence[str]) -> dict[str, Any]:
    from wmr_control.storage.params_files import parse_assignment  # YAML: when a key is given

    return dict(parse_assignment(item) for item in items)


def file_values(params_file: str | None) -> dict[str, Any]:
    """The simulation keys of a params file's ``/**`` section (other ROS keys are ignored)."""
    if params_file is None:
        return {}
    if not params_file:
        raise CliError("--params-file: empty file name")
    from wmr_control.model.robot import RobotParams
    from wmr_control.paths import PATH_NAMES
    from wmr_control.sim.config import CONTROLLER_GROUPS
    from wmr_control.storage.params_files import read_ros_params

    ours = set(RobotParams.GROUPS) | set(CONTROLLER_GROUPS) | set(PATH_NAMES)
    return {k: v for k, v in read_ros_params(params_file).items() if k.split(".", 1)[0] in ours}


def voltages(text: str) -> tuple[float, float]:
    try:
        u_r, u_l = (float(v) for v in text.split(","))
    except ValueError:
        raise CliError(f"--open-loop expects U_R,U_L in volts, got {text[:60]!r}") from None
    if not (math.isfinite(u_r) and math.isfinite(u_l)):
        raise CliError(f"--open-loop voltages must be finite, got {text[:60]!r}")
    return u_r, u_l


def surface(items: Sequence[str], params_file: str | None = None) -> tuple[Any, ...]:
    """``--surface`` values (each ``model.contact.parse_surface``'s syntax: a patch, or several
    split by ``;``) -> the floor's patches, in order, after a params file's ``/**`` ``surface``
    (sim_plant's parameter: the same floor for the batch run); CliError naming the bad one."""
    from wmr_control.base.spec import ParameterError
    from wmr_control.model.contact import MAX_PATCHES, parse_patch, parse_surface

    patches: list[Any] = []
    if params_file:
        from wmr_control.storage.params_files import read_ros_params

        given = read_ros_params(params_file).get("surface", "")
        try:
            if not isinstance(given, str):
                raise ParameterError(f"expected a string of patches, got {type(given).__name__}")
            patches += parse_surface(given)
        except ParameterError as exc:
            raise CliError(f"--params-file {params_file}: surface: {exc}") from None
    for item in items:
        try:  # an item with no patch at all is parse_patch's error (friction=MU is required)
            patches += parse_surface(item) or (parse_patch(item),)
        except ParameterError as exc:  # it names the patch
            raise CliError(f"--surface: {exc}") from None
    if len(patches) > MAX_PATCHES:
        raise CliError(f"--surface: at most {MAX_PATCHES} patches, got {len(patches)}")
    return tuple(patches)


def refuse_idle_surface(patches: Sequence[Any], slips: bool) -> None:
    """``--surface`` where no wheel slips would do nothing: refused (the one rule)."""
    if patches and not slips:
        raise CliError("--surface would do nothing on wheels that do not slip (contact.model "
                       "0, or --plant kinematic): add --set contact.model=1, or drop it")


# One rule for options -------------------------------------------------------------------------

def given(args: argparse.Namespace, dest: str) -> bool:
    """Whether option ``dest`` was given a value other than its default."""
    defaults = getattr(args, "option_defaults", {})
    return getattr(args, dest, None) != defaults.get(dest)


def refuse_idle(args: argparse.Namespace, dests: Sequence[str], why: str) -> None:
    """The one rule for every command: an option given where it would do nothing is refused
    in one line (silently ignoring it hides a mistake), as ``why`` explains."""
    idle = ["--" + d.replace("_", "-") for d in dests if given(args, d)]
    if idle:
        raise CliError(f"{', '.join(idle)} would do nothing {why}: drop "
                       f"{'it' if len(idle) == 1 else 'them'}")


def outputs(p: argparse.ArgumentParser, csv_help: str) -> None:
    """The files a run can write."""
    p.add_argument("--csv", metavar="FILE", help=csv_help)
    p.add_argument("--json", metavar="FILE", help="write the metrics as JSON")
    p.add_argument("--plot", metavar="FILE", help="write the paper-style figure (PNG)")


MAX_SEED = 2**64 - 1


def seed(text: str) -> int:
    """argparse type of every seed option: a whole number from 0 to 2**64 - 1 (what numpy's
    generators take); argparse's error then names the option."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a seed is a whole number, got {text[:40]!r}"
                                         ) from None
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"a seed is from 0 to 2**64 - 1, got {text[:40]}")
    return value
