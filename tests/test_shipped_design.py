"""The shipped tuned design (configs/dq250_identified.toml) on the physical simulator: it must keep beating PI and Smith.

A smaller validation than `codegen compare` (few seeds, the ±20 % corners of
two parameters), run on every change, so a change that loses the result
docs/results.md reports fails here.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from codegen.study.closedloop import configured_controller_name
from codegen.base.config import load_config
from codegen.study.campaign.requirements import evaluate

ROOT = Path(__file__).resolve().parents[1]
CFG = load_config(ROOT / "configs" / "dq250.toml")
TUNED = load_config(ROOT / "configs" / "dq250_identified.toml")


def _checks(rep, name):
    return {c.key: c for c in rep.checks[name]}


def test_the_tuned_buffered_gpc_beats_pi_and_smith_on_the_physical_plant_and_its_spread():
    assert TUNED.codegen.method == "buffered" and configured_controller_name(TUNED) == "gpc_tuned"
    c = dataclasses.replace(CFG.compare, runs=4, steps=(0.01, 0.2))
    s = dataclasses.replace(CFG.spread, parameters=("K", "A_t"), runs=3)
    rep = evaluate(dataclasses.replace(CFG, compare=c, spread=s), TUNED)
    tuned, pi, smith = (_checks(rep, n) for n in ("gpc_tuned", "pi", "smith"))
    assert tuned["stability"].status == "pass" and tuned["stability"].of == 1 + 8
    # Overshoot: the requirement holds (2 %), nominal and over the spread, where PI and Smith miss it.
    assert tuned["overshoot_max_pct"].value <= 2.0 < min(pi["overshoot_max_pct"].value,
                                                        smith["overshoot_max_pct"].value)
    assert tuned["robust_overshoot_max_pct"].value <= 10.0
    # Settling at least 2.5 times faster than the best of PI and Smith on every step.
    assert tuned["speedup_min"].value >= 2.5 and math.isfinite(tuned["settling_time_max"].value)
    assert tuned["settling_time_max"].value < 0.5 * min(pi["settling_time_max"].value,
                                                        smith["settling_time_max"].value)
