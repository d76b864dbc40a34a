"""Seeded parameter draws of a campaign: run i's Table 1 values, reproducible from (seed, i, name) alone.

Each parameter of run i has its own generator,
``numpy.random.default_rng(SeedSequence([seed, i, crc32(name)]))``, so a
draw depends on the campaign seed, the run and the parameter's name only:
not on the chunking, the executor, the order of the ``[parameters]`` table
or which other parameters are drawn. Values are absolute (SI units), on the
spread base of the plant (:func:`codegen.study.campaign.spread.spread_base`).
"""

from __future__ import annotations

import dataclasses
import zlib
from typing import Sequence

import numpy as np

from codegen.base.config import PlantParams
from codegen.study.campaign.spec import NORMAL_TRUNCATE, Distribution
from codegen.study.campaign.spread import spread_base

__all__ = ["draw", "plant_of"]


def _rng(seed: int, run: int, name: str) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(run), zlib.crc32(name.encode())]))


def draw(parameters: Sequence[Distribution], nominal: PlantParams, seed: int, run: int) -> tuple[float, ...]:
    """The values of ``parameters`` for run ``run`` (in their order), around ``nominal``'s spread base.

    Examples
    --------
    >>> from codegen.study.campaign.spec import Distribution
    >>> p = (Distribution("K", "uniform", 20.0),)
    >>> draw(p, PlantParams(), 1, 0) == draw(p, PlantParams(), 1, 0)
    True
    """
    base = spread_base(nominal)
    out = []
    for d in parameters:
        rng = _rng(seed, run, d.name)
        if d.kind == "values":
            out.append(float(d.values[int(rng.integers(len(d.values)))]))
            continue
        if d.kind == "uniform":
            x = rng.uniform(-d.value, d.value)
        else:
            while True:  # redrawn beyond NORMAL_TRUNCATE σ: the tails cannot flip a parameter's sign
                z = rng.standard_normal()
                if abs(z) <= NORMAL_TRUNCATE:
                    break
            x = d.value * z
        out.append(float(getattr(base, d.name) * (1.0 + x / 100.0)))
    return tuple(out)


def plant_of(parameters: Sequence[Distribution], nominal: PlantParams, values: Sequence[float]) -> PlantParams:
    """The spread base of ``nominal`` with the drawn ``values`` of ``parameters``."""
    return dataclasses.replace(spread_base(nominal), **{d.name: float(v) for d, v in zip(parameters, values)})
