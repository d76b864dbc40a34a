"""Plant spread: the Table 1 parameter sets a robustness check runs the physical simulator on.

Each spread plant scales some of the ``[compare.spread]`` parameters by
1 − p or 1 + p (p = ``percent``/100), the others nominal:

- *one at a time*: every parameter low, then high (2·n plants), labelled
  ``"K_q-20%"``, ``"K_q+20%"``;
- *corners*: every parameter at one of its ends (2ⁿ plants), labelled
  ``"corner K_q+ beta_e- K+ A_t-"``; the first parameter varies slowest and
  ``-`` comes before ``+`` (binary counting, low end first).

One-at-a-time plants come first, then the corners; a plant equal to one
listed before it (a corner of a single parameter is a one-at-a-time plant;
at 0 % every plant is the nominal one) is left out, so the list has no
duplicates and its order depends on the spec only.

**Volumes.** The spread varies the plant the simulator integrates.  With
``plant.omega_source = "listed"`` the simulator's volumes follow from the
listed break frequencies, V_C = β_e K_1/ω_1, V_D = β_e K_2/ω_2,
V_t = β_e K_ce/ω_3, so scaling β_e alone would leave β_e/V_C, β_e/V_D and
β_e/V_t unchanged (only the clutch chamber's β_e/V_L would move), and
scaling K_1 would also rescale V_C.  Every spread plant is therefore built
on the nominal plant's *effective* volumes: V_C, V_D, V_t are replaced by
:meth:`PlantParams.effective_volumes` and ``omega_source`` by
``"derived"`` (the same matrices, bit for bit), and then the parameters are
scaled.  So scaling ``beta_e`` scales the oil stiffness β_e/V of all four
chambers (sensed chambers, main chamber, clutch chamber) and nothing else;
``K_1``, ``K_2``, ``K_C``, ``K_l`` change only the flow coefficients; the
volumes change only when ``V_C``, ``V_D``, ``V_t`` or ``V_L`` are spread.
``omega_1..3`` and ``w`` then do not enter the model, and spreading them is
refused.
"""

from __future__ import annotations

import dataclasses
import itertools

from codegen.base.config import PlantParams, SpreadSpec
from codegen.base.errors import CodegenError

__all__ = ["SpreadError", "NO_EFFECT", "spread_base", "spread_plants"]

NO_EFFECT = ("omega_1", "omega_2", "omega_3", "w")
"""Table 1 floats that do not enter the simulated plant once its volumes are fixed (see the module docstring)."""


class SpreadError(CodegenError):
    """A plant spread names a parameter that cannot be spread."""


def spread_base(params: PlantParams) -> PlantParams:
    """``params`` with its effective volumes written out and ``omega_source = "derived"``.

    The simulator builds the same matrices from both (the volumes are the
    same floats), so this is the nominal plant the spread scales.
    """
    V_C, V_D, V_t = params.effective_volumes()
    return dataclasses.replace(params, V_C=V_C, V_D=V_D, V_t=V_t, omega_source="derived")


def _fmt(percent: float) -> str:
    return f"{percent:g}%"


def spread_plants(params: PlantParams, spec: SpreadSpec) -> list[tuple[str, PlantParams]]:
    """The spread plants of ``spec`` around ``params``: (label, parameters), in a fixed order.

    Parameters
    ----------
    params : PlantParams
        The nominal plant.
    spec : SpreadSpec
        Parameters, ±percent, and which families (one at a time, corners).

    Returns
    -------
    list of (str, PlantParams)
        One-at-a-time plants (each parameter low, then high), then the 2ⁿ
        corners; duplicates of an earlier plant left out. Empty when
        ``spec`` names no parameter or selects neither family.

    Raises
    ------
    SpreadError
        For a name that is not a float of :class:`PlantParams`, or one that
        does not enter the simulated plant (:data:`NO_EFFECT`).

    Examples
    --------
    >>> from codegen.base.config import SpreadSpec
    >>> [label for label, _ in spread_plants(PlantParams(), SpreadSpec(parameters=("K",), corners=False))]
    ['K-20%', 'K+20%']
    >>> len(spread_plants(PlantParams(), SpreadSpec(parameters=("K", "A_t"), one_at_a_time=False)))
    4
    """
    floats = {f.name for f in dataclasses.fields(PlantParams) if f.type in ("float", float)}
    for name in spec.parameters:
        if name not in floats:
            raise SpreadError(f"compare.spread.parameters: {name!r} is not a numeric Table 1 parameter")
        if name in NO_EFFECT:
            raise SpreadError(f"compare.spread.parameters: {name!r} does not enter the simulated plant "
                              f"(spread the quantities it is derived from instead)")
    base = spread_base(params)
    p = spec.percent / 100.0
    factor = {-1: 1.0 - p, +1: 1.0 + p}

    def plant(signs: dict[str, int]) -> PlantParams:
        return dataclasses.replace(base, **{n: getattr(base, n) * factor[s] for n, s in signs.items()})

    candidates: list[tuple[str, PlantParams]] = []
    if spec.one_at_a_time:
        for name in spec.parameters:
            for s, mark in ((-1, "-"), (+1, "+")):
                candidates.append((f"{name}{mark}{_fmt(spec.percent)}", plant({name: s})))
    if spec.corners and spec.parameters:
        for signs in itertools.product((-1, +1), repeat=len(spec.parameters)):
            label = "corner " + " ".join(f"{n}{'-' if s < 0 else '+'}" for n, s in zip(spec.parameters, signs))
            candidates.append((label, plant(dict(zip(spec.parameters, signs)))))
    out: list[tuple[str, PlantParams]] = []
    seen: set[PlantParams] = set()
    for label, pp in candidates:
        if pp not in seen:
            seen.add(pp)
            out.append((label, pp))
    return out
