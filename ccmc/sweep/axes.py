"""The values of a sweep axis: a grid (every value) or a seeded random draw per sample.

An axis's values are resolved once, in ccmc units (mm, rad), from its generator: ``values``
(as listed), ``grid`` (evenly spaced), ``log`` (geometric), or for random axes ``uniform``,
``normal`` (optionally clipped) and ``choice``. A random axis draws its value of sample ``s``
from a generator seeded by the sweep's seed, ``s`` and the axis's name
(:func:`sample_rng`), so a run's values depend on nothing but the sweep file and its place
in it: not on batches, workers or the order runs finish in, and adding an axis does not
change the draws of the others. Every grid point sees the same random samples.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ccmc.spec.quantity import parse_quantity
from ccmc.spec.sweep import AxisSpec, NormalSpec, RangeSpec, UniformSpec
from ccmc.spec.task import Relative


class AxisValueError(ValueError):
    """A value of an axis that cannot be used; ``path`` is where it is, under the axis."""

    def __init__(self, message: str, path: tuple[str | int, ...] = ()) -> None:
        super().__init__(message)
        self.path = path


def number(value: Any, unit: str, path: tuple[str | int, ...] = ()) -> float:
    """A plain number (already mm or rad) or text with a unit, as a float in ``unit`` (mm or rad)."""
    try:
        return parse_quantity(value, "length" if unit == "mm" else "angle")
    except ValueError as exc:
        raise AxisValueError(str(exc), path) from None


def _range(spec: RangeSpec, unit: str, log: bool, key: str) -> list[float]:
    start = number(spec.start, unit, (key, "from"))
    stop = number(spec.stop, unit, (key, "to"))
    if log:
        if not (start > 0 and stop > 0):
            raise AxisValueError(f"log needs from and to > 0, got {start:g} and {stop:g}", (key,))
        values = np.geomspace(start, stop, spec.count)
    else:
        values = np.linspace(start, stop, spec.count)
    return [float(v) for v in values]


@dataclass(frozen=True)
class Draw:
    """How a random axis draws one value from a numpy Generator."""

    kind: str
    a: float = 0.0
    b: float = 0.0
    low: float = -math.inf
    high: float = math.inf
    choices: tuple[Any, ...] = ()

    def __call__(self, rng: np.random.Generator) -> Any:
        if self.kind == "uniform":
            return float(rng.uniform(self.a, self.b))
        if self.kind == "normal":
            return float(np.clip(rng.normal(self.a, self.b), self.low, self.high))
        return self.choices[int(rng.integers(len(self.choices)))]


def _uniform(spec: UniformSpec, unit: str) -> Draw:
    low = number(spec.low, unit, ("uniform", "low"))
    high = number(spec.high, unit, ("uniform", "high"))
    if not low <= high:
        raise AxisValueError(f"low ({low:g}) is above high ({high:g})", ("uniform",))
    return Draw("uniform", low, high)


def _normal(spec: NormalSpec, unit: str) -> Draw:
    mean = number(spec.mean, unit, ("normal", "mean"))
    sd = number(spec.sd, unit, ("normal", "sd"))
    if sd < 0:
        raise AxisValueError(f"sd must be >= 0, got {sd:g}", ("normal", "sd"))
    low = -math.inf if spec.low is None else number(spec.low, unit, ("normal", "low"))
    high = math.inf if spec.high is None else number(spec.high, unit, ("normal", "high"))
    if not low <= high:
        raise AxisValueError(f"low ({low:g}) is above high ({high:g})", ("normal",))
    return Draw("normal", mean, sd, low, high)


def grid_values(axis: AxisSpec, convert: Any) -> list[Any]:
    """The values of a grid axis, each passed through ``convert(value, path)`` (``values``) or
    made from the range in ``convert.unit`` (``grid``, ``log``)."""
    if axis.values is not None:
        return [convert(v, ("values", i)) for i, v in enumerate(axis.values)]
    spec = axis.grid if axis.grid is not None else axis.log
    assert spec is not None
    key = "grid" if axis.grid is not None else "log"
    return [convert(v, (key,)) for v in _range(spec, convert.unit, key == "log", key)]


def random_draw(axis: AxisSpec, convert: Any) -> Draw:
    """The draw of a random axis (values through ``convert`` as for :func:`grid_values`)."""
    if axis.uniform is not None:
        return Draw("uniform", *_checked_pair(_uniform(axis.uniform, convert.unit), convert))
    if axis.normal is not None:
        d = _normal(axis.normal, convert.unit)
        convert(d.a, ("normal", "mean"))
        return d
    assert axis.choice is not None
    return Draw("choice", choices=tuple(convert(v, ("choice", i)) for i, v in enumerate(axis.choice)))


def _checked_pair(d: Draw, convert: Any) -> tuple[float, float]:
    convert(d.a, ("uniform", "low"))
    convert(d.b, ("uniform", "high"))
    return d.a, d.b


def _axis_salt(name: str) -> int:
    return int.from_bytes(hashlib.sha256(name.encode("utf-8", "surrogatepass")).digest()[:8], "little")


def sample_rng(seed: int, sample: int, axis_name: str) -> np.random.Generator:
    """The generator of random axis ``axis_name`` for sample ``sample`` of a sweep seeded ``seed``."""
    return np.random.default_rng(np.random.SeedSequence(entropy=seed, spawn_key=(sample, _axis_salt(axis_name))))


def relative_or_number(value: Any, unit: str, path: tuple[str | int, ...]) -> Any:
    """A bound's value: ``{relative: k}`` kept as such (as a dict), else a number in ``unit``."""
    if isinstance(value, Relative):
        return value.model_dump(exclude_none=True)
    return number(value, unit, path)
