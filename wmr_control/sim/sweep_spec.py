"""What a sweep varies: ``--grid KEY=LO:HI:N`` axes, ``--random KEY=DIST:A:B`` draws and
fixed ``KEY=VALUE`` values, parsed into the points of a sweep (grids multiply)."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from wmr_control.base.spec import ParameterError, short_repr
from wmr_control.storage.params_files import parse_assignment

MAX_GRID_VALUES = 10_000  # values of one --grid axis
MAX_RUNS = 1_000_000  # runs of one sweep
DISTRIBUTIONS = ("normal", "uniform", "loguniform")


class SpecError(ParameterError):
    """A bad ``--grid`` / ``--random`` spec: one line naming it."""


# Specs ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class GridAxis:
    """``key`` over ``values`` (one grid axis)."""

    key: str
    values: tuple[float, ...]


@dataclass(frozen=True)
class Distribution:
    """``key`` drawn from ``kind`` with parameters ``a``, ``b`` (mean/std or low/high)."""

    key: str
    kind: str
    a: float
    b: float

    def draw(self, rng: np.random.Generator, n: int) -> np.ndarray:
        if self.kind == "normal":
            return rng.normal(self.a, self.b, n)
        if self.kind == "uniform":
            return rng.uniform(self.a, self.b, n)
        return np.exp(rng.uniform(math.log(self.a), math.log(self.b), n))


def _numbers(option: str, text: str, parts: Sequence[str], names: Sequence[str]) -> list[float]:
    if len(parts) != len(names):
        raise SpecError(f"{option} {text}: expected {':'.join(names)}")
    out = []
    for name, raw in zip(names, parts, strict=True):
        try:
            value = float(raw)
        except ValueError:
            raise SpecError(f"{option} {text}: {name} {raw!r} is not a number") from None
        if not math.isfinite(value):
            raise SpecError(f"{option} {text}: {name} must be finite, got {raw!r}")
        out.append(value)
    return out


def _key_and_rest(option: str, text: str) -> tuple[str, str]:
    key, sep, rest = text.partition("=")
    key = key.strip()
    if not sep or not key or not rest.strip():
        raise SpecError(f"{option} expects KEY=SPEC, got {short_repr(text)}")
    return key, rest.strip()


def parse_grid(text: str) -> GridAxis:
    """``"fbl.k_l=-80:-10:8"`` -> 8 values from -80 to -10 (ends included)."""
    key, rest = _key_and_rest("--grid", text)
    lo, hi, n = _numbers("--grid", text, rest.split(":"), ("LO", "HI", "N"))
    if n != int(n) or not 1 <= n <= MAX_GRID_VALUES:
        raise SpecError(f"--grid {text}: N must be a whole number from 1 to {MAX_GRID_VALUES}, "
                        f"got {n:g}")
    if n > 1 and not lo < hi:
        raise SpecError(f"--grid {text}: LO ({lo:g}) must be below HI ({hi:g})")
    if n == 1 and lo != hi:
        raise SpecError(f"--grid {text}: one value needs LO = HI")
    return GridAxis(key, tuple(float(v) for v in np.linspace(lo, hi, int(n))))


def parse_random(text: str) -> Distribution:
    """``"chassis.mass=normal:80:8"``, ``"motor.coulomb_friction=uniform:0:0.01"``,
    ``"pid.kp=loguniform:1:40"``."""
    key, rest = _key_and_rest("--random", text)
    kind, _, args = rest.partition(":")
    if kind not in DISTRIBUTIONS:
        raise SpecError(f"--random {text}: unknown distribution {short_repr(kind)} (choose from "
                        f"{', '.join(DISTRIBUTIONS)})")
    names = ("MEAN", "STD") if kind == "normal" else ("LO", "HI")
    a, b = _numbers("--random", text, args.split(":") if args else [], names)
    if kind == "normal" and not b > 0:
        raise SpecError(f"--random {text}: STD must be positive, got {b:g}")
    if kind != "normal" and not a < b:
        raise SpecError(f"--random {text}: LO ({a:g}) must be below HI ({b:g})")
    if kind == "loguniform" and not a > 0:
        raise SpecError(f"--random {text}: loguniform needs LO > 0, got {a:g}")
    return Distribution(key, kind, a, b)


def points(grid: Sequence[GridAxis] = (), random: Sequence[Distribution] = (),
           runs: int = 0, seed: int = 0) -> list[dict[str, float]]:
    """The runs' varied values: the grid's product (the first axis slowest), or ``runs``
    draws of the random keys (the same seed gives the same draws)."""
    if grid and random:
        raise SpecError("--grid and --random cannot be mixed in one sweep")
    keys = [a.key for a in grid] + [d.key for d in random]
    dup = next((k for k in keys if keys.count(k) > 1), None)
    if dup:
        raise SpecError(f"{dup} is varied twice")
    if grid:
        total = math.prod(len(a.values) for a in grid)
        if total > MAX_RUNS:
            raise SpecError(f"the grid has {total} runs, more than {MAX_RUNS}")
        return [dict(zip(keys, combo, strict=True))
                for combo in itertools.product(*(a.values for a in grid))]
    if random:
        if not 1 <= runs <= MAX_RUNS:
            raise SpecError(f"--runs must be from 1 to {MAX_RUNS} with --random, got {runs}")
        rng = np.random.default_rng(seed)
        drawn = [d.draw(rng, runs) for d in random]
        return [{d.key: float(col[i]) for d, col in zip(random, drawn, strict=True)}
                for i in range(runs)]
    raise SpecError("nothing to sweep: give --grid KEY=LO:HI:N or --random KEY=DIST:A:B")


def fixed_values(items: Sequence[str]) -> dict[str, Any]:
    """``--set`` items as a dict (as ``wmr simulate`` parses them)."""
    return dict(parse_assignment(item) for item in items)
