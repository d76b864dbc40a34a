"""The range and cross-field checks of a parsed config, table by table, the first failure raised.

Like :mod:`codegen.base.limits` it reads the config by its fields only, so
:mod:`codegen.base.config` (which defines them) can call it; its
:class:`RangeError` becomes the parser's ``ConfigError`` with the same message.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from codegen.base.cnames import RenderError, check_c_identifier, check_prefix
from codegen.base.errors import CodegenError
from codegen.base.limits import limit

__all__ = ["METHODS", "RangeError", "check_ranges"]

METHODS = ("gain_scheduled", "average", "identification", "buffered")
"""The delay-handling methods: the paper's three and the buffered (constant-delay) receiver."""


class RangeError(CodegenError):
    """A config field is out of its range or disagrees with another (``parse_config`` raises it as ConfigError)."""


_FLOAT32_MAX = 3.4028234663852886e38

# Listed in Table 1 but not read by the simulator (the ω are derived, the area gradient is inside K_q).
_NO_EFFECT = frozenset({"omega_1", "omega_2", "omega_3", "w"})


def _fail(where: str, key: str, reason: str) -> RangeError:
    return RangeError(f"{where}: {key}: {reason}")


class _Need:
    """``need(ok, key, reason)``: raise the one-line RangeError of ``key`` unless ``ok``."""

    def __init__(self, where: str):
        self.where = where

    def __call__(self, ok: bool, key: str, reason: str) -> None:
        if not ok:
            raise _fail(self.where, key, reason)


def check_ranges(cfg, where: str) -> None:
    """Every range and cross-field rule of ``cfg``, table by table, the first failure raised (:class:`RangeError`)."""
    need = _Need(where)
    for check in (_check_plant, _check_model, _check_identification, _check_gpc, _check_compare, _check_tune,
                  _check_actuator, _check_codegen, _check_simulate):
        check(cfg, need)


def _check_plant(cfg, need: _Need) -> None:
    """sampling.T and [plant]: Table 1 within 10^6 either way, signs, the supply pressures."""
    p = cfg.plant
    need(1e-6 <= cfg.T <= 1.0, "sampling.T", f"must be in [1e-6, 1] s (got {cfg.T!r})")
    for f in dataclasses.fields(p):
        default, v = f.default, getattr(p, f.name)
        if not isinstance(default, float):
            continue
        # Table 1 scaled by up to 10^6 either way: beyond, the simulator's stiff solve loses all precision.
        ok = (v == 0.0 or 1e-6 * default <= abs(v) <= 1e6 * default) if default > 0 else abs(v) <= 1e6
        need(ok, f"plant.{f.name}", f"{v!r} is outside 1e-6..1e6 x Table 1's {default!r}"
             if default > 0 else f"{v!r} is outside [-1e6, 1e6]")
    positive = ["M_v", "beta_e", "omega_1", "omega_2", "omega_3", "K_1", "K_2", "K_q", "V_C", "V_D",
                "V_t", "C", "D", "M_p", "V_L", "A_t", "K", "k_b", "L", "R", "K_3"]
    for name in positive:
        v = getattr(p, name)
        need(v > 0, f"plant.{name}", f"must be > 0 (got {v!r})")
    for name in ["K_e", "K_C", "K_D", "K_l", "B_f", "k_a", "w", "alpha", "P_S", "P_T"]:
        v = getattr(p, name)
        need(v >= 0, f"plant.{name}", f"must be >= 0 (got {v!r})")
    need(p.P_S > p.P_T, "plant.P_S", f"must exceed plant.P_T (got {p.P_S!r} <= {p.P_T!r})")
    need(p.clutch_flow in ("leaves_main", "literal"), "plant.clutch_flow",
         f"must be \"leaves_main\" or \"literal\" (got {p.clutch_flow!r})")
    need(p.omega_source in ("derived", "listed"), "plant.omega_source",
         f"must be \"derived\" or \"listed\" (got {p.omega_source!r})")


def _check_model(cfg, need: _Need) -> None:
    """[model]: the source, a monic A, a B with a steady-state gain."""
    m = cfg.model
    need(m.source in ("paper", "identified"), "model.source",
         f"must be \"paper\" or \"identified\" (got {m.source!r})")
    need(len(m.A) >= 1 and m.A[0] == 1.0, "model.A", f"must be monic: A[0] = 1 (got {m.A!r})")
    need(any(b != 0.0 for b in m.B), "model.B", "must have a non-zero coefficient")
    need(sum(m.B) != 0.0, "model.B", "B(1) = 0: the model has no steady-state gain")


def _check_identification(cfg, need: _Need) -> None:
    """[identification]: the PRBS experiment."""
    ident = cfg.identification
    need(ident.amplitude > 0, "identification.amplitude", f"must be > 0 (got {ident.amplitude!r})")
    need(2 <= ident.prbs_bits <= 20, "identification.prbs_bits", f"must be in 2..20 (got {ident.prbs_bits})")
    need(ident.bit_hold >= 1, "identification.bit_hold", f"must be >= 1 (got {ident.bit_hold})")
    need(ident.na >= 1, "identification.na", f"must be >= 1 (got {ident.na})")
    need(ident.nb >= 1, "identification.nb", f"must be >= 1 (got {ident.nb})")
    need(1 <= ident.nk <= 1000, "identification.nk", f"must be in 1..1000 (got {ident.nk})")
    need(1 <= ident.validation_seed <= 2 ** ident.prbs_bits - 1, "identification.validation_seed",
         f"must be in 1..2^prbs_bits - 1 = {2 ** ident.prbs_bits - 1} (a PRBS register start; got "
         f"{ident.validation_seed})")
    need(ident.settle_time >= 0, "identification.settle_time", f"must be >= 0 (got {ident.settle_time!r})")
    split = cfg.ident_data.split
    need(0.0 < split < 1.0, "identification.data.split", f"must be in (0, 1) (got {split!r})")


def _check_gpc(cfg, need: _Need) -> None:
    """[gpc]: horizons, weights, the delay range, the schedule window and the buffered receiver."""
    g = cfg.gpc
    need(g.d_min >= 0, "gpc.d_min", f"must be >= 0 (got {g.d_min})")
    need(g.d_max >= g.d_min, "gpc.d_max",
         f"delay range is empty: d_max = {g.d_max} < d_min = {g.d_min}")
    need(g.hc >= 1, "gpc.hc", f"must be >= 1 (got {g.hc})")
    need(g.hi_after_delay >= 1, "gpc.hi_after_delay", f"must be >= 1 (got {g.hi_after_delay})")
    need(g.hp_after_delay >= g.hi_after_delay, "gpc.hp_after_delay",
         f"hp < hi: hp_after_delay = {g.hp_after_delay} < hi_after_delay = {g.hi_after_delay}")
    need(g.lam >= 0, "gpc.lambda", f"must be >= 0 (got {g.lam!r})")
    need(0 <= g.reference_alpha < 1, "gpc.reference_alpha",
         f"must be in [0, 1) (got {g.reference_alpha!r})")

    for key in ("lambda_average", "lambda_identification", "lambda_scheduled"):
        v = getattr(g, key)
        need(v >= 0 or v == -1.0, f"gpc.{key}", f"must be >= 0, or omitted to use gpc.lambda (got {v!r})")
    need(1 <= g.schedule_window <= 1000, "gpc.schedule_window", f"N must be in 1..1000 (got {g.schedule_window})")
    need(g.schedule_tau in ("message", "age"), "gpc.schedule_tau",
         f"must be \"message\" or \"age\" (got {g.schedule_tau!r})")
    need(g.horizon_rule in ("paper", "free"), "gpc.horizon_rule",
         f"must be \"paper\" or \"free\" (got {g.horizon_rule!r})")
    _check_t_filter(g.t_filter, need.where)
    need(g.buffer_delay == -1 or 0 <= g.buffer_delay <= 1000, "gpc.buffer_delay",
         f"must be in 0..1000, or -1 for the network's sensor delay bound (got {g.buffer_delay})")
    need(g.buffered_design_delay >= -1, "gpc.buffered_design_delay",
         f"must be >= 0, or -1 for the automatic rule (got {g.buffered_design_delay})")
    need(g.lambda_buffered >= 0 or g.lambda_buffered == -1.0, "gpc.lambda_buffered",
         f"must be >= 0, or omitted to use gpc.lambda (got {g.lambda_buffered!r})")


def _check_compare(cfg, need: _Need) -> None:
    """[pi], [compare] and [compare.spread] (with the robust requirements that need spread plants)."""
    pi = cfg.pi
    need(pi.tau_cl_factor > 0, "pi.tau_cl_factor", f"must be > 0 (got {pi.tau_cl_factor!r})")
    cmp_ = cfg.compare
    need(cmp_.scenario in ("step", "ramp", "sequence"), "compare.scenario",
         f"must be \"step\", \"ramp\" or \"sequence\" (got {cmp_.scenario!r})")
    need(cmp_.duration > 0, "compare.duration", f"must be > 0 (got {cmp_.duration!r})")
    need(cmp_.runs >= 1, "compare.runs", f"must be >= 1 (got {cmp_.runs})")
    need(cmp_.step != 0, "compare.step", "must be non-zero")
    idc = cmp_.identified_config
    need(idc == "" or (idc.endswith(".toml") and "\x00" not in idc and not Path(idc).is_absolute()),
         "compare.identified_config", f"must be a relative path of a .toml file (got {idc!r})")
    need(all(v > 0 for v in cmp_.steps), "compare.steps",
         f"sizes must be > 0 (each gives a step up and a step down; got {list(cmp_.steps)!r})")
    need(len(set(cmp_.steps)) == len(cmp_.steps), "compare.steps", f"names a size twice (got {list(cmp_.steps)!r})")
    need(len(cmp_.steps) <= 20, "compare.steps", f"at most 20 sizes (got {len(cmp_.steps)})")
    need(cmp_.scenario_duration >= 2 * cfg.T, "compare.scenario_duration",
         f"must be at least two samples of T = {cfg.T!r} s (got {cmp_.scenario_duration!r})")
    sp = cfg.spread
    spreadable = {f.name for f in dataclasses.fields(cfg.plant) if f.type in ("float", float)}
    for name in sp.parameters:
        need(name in spreadable, "compare.spread.parameters",
             f"{name!r} is not a numeric Table 1 parameter")
    need(len(set(sp.parameters)) == len(sp.parameters), "compare.spread.parameters", "names a parameter twice")
    need(len(sp.parameters) <= 8, "compare.spread.parameters", f"at most 8 (2^n corners; got {len(sp.parameters)})")
    need(0 <= sp.percent <= 50, "compare.spread.percent",
         f"must be in [0, 50]: larger spreads bring parameters such as k_b near 0, where the model's "
         f"equations are singular (got {sp.percent!r})")
    for name in sp.parameters:
        need(name not in _NO_EFFECT, "compare.spread.parameters",
             f"{name!r} does not enter the simulated plant (spread the quantities it is derived from)")
    no_plants = not sp.parameters or not (sp.one_at_a_time or sp.corners)
    rq0 = cfg.requirements
    need(not no_plants or (math.isinf(rq0.robust_overshoot_max_pct) and math.isinf(rq0.robust_settling_max)),
         "compare.spread.parameters",
         "no spread plants, but requirements.robust_* are checked; name parameters or set those bounds to inf")
    need(1 <= sp.runs <= 100_000, "compare.spread.runs", f"must be in 1..100000 (got {sp.runs})")


def _check_tune(cfg, need: _Need) -> None:
    """[tune] candidate lists and budgets, then [requirements] bounds."""
    tu = cfg.tune
    # TOML keys; "lambda" is the field lam (a Python keyword)
    for name, lo, hi, integer in (("hc", 1, limit("gpc.hc"), True), ("hp_after_delay", 1, limit("gpc.hp_after_delay"), True),
                                  ("lambda", 0, 1e12, False),
                                  ("t_root", 0, 0.999, False), ("t_order", 0, 6, True),
                                  ("buffer_delay", -1, 1000, True), ("design_delay_offset", 0, 1000, True)):
        for v in getattr(tu, "lam" if name == "lambda" else name):
            need(lo <= v <= hi and (not integer or v == int(v)), f"tune.{name}",
                 f"values must be {'integers ' if integer else ''}in [{lo:g}, {hi:g}] (got {v!r})")
    need(1 <= tu.screen_runs <= 10_000, "tune.screen_runs", f"must be in 1..10000 (got {tu.screen_runs})")
    need(1 <= tu.neighbourhood <= 100, "tune.neighbourhood", f"must be in 1..100 (got {tu.neighbourhood})")
    need(1 <= tu.finalists <= 100, "tune.finalists", f"must be in 1..100 (got {tu.finalists})")
    rq = cfg.requirements
    for f in dataclasses.fields(rq):
        v = getattr(rq, f.name)
        need(v >= 0, f"requirements.{f.name}", f"must be >= 0 (got {v!r})")


def _check_actuator(cfg, need: _Need) -> None:
    """[actuator]: the limits, and every voltage of the other tables within them."""
    m, ident = cfg.model, cfg.identification
    a = cfg.actuator
    need(a.u_max > a.u_min, "actuator.u_max", f"must exceed actuator.u_min (got {a.u_max!r} <= {a.u_min!r})")
    if cfg.codegen.numeric_type == "float32":
        for key, v in (("actuator.u_min", a.u_min), ("actuator.u_max", a.u_max), ("model.y0", m.y0)):
            need(abs(v) <= _FLOAT32_MAX, key,
                 f"{v!r} is outside float32's finite range (codegen.numeric_type = \"float32\")")
    for key, v in (("model.u0", m.u0), ("identification.u0", ident.u0), ("simulate.u_initial", cfg.simulate.u_initial),
                   ("simulate.u_final", cfg.simulate.u_final), ("simulate.prbs_low", cfg.simulate.prbs_low),
                   ("simulate.prbs_high", cfg.simulate.prbs_high)):
        need(a.u_min <= v <= a.u_max, key,
             f"{v!r} V is outside the actuator range [{a.u_min!r}, {a.u_max!r}] V")
    need(a.u_min <= ident.u0 - ident.amplitude and ident.u0 + ident.amplitude <= a.u_max,
         "identification.amplitude",
         f"the PRBS levels {ident.u0 - ident.amplitude:g}..{ident.u0 + ident.amplitude:g} V leave the actuator "
         f"range [{a.u_min!r}, {a.u_max!r}] V")


def _check_codegen(cfg, need: _Need) -> None:
    """[codegen] and [codegen.fixed]: method, numeric type, formats, ranges and the C prefix."""
    m = cfg.model
    c = cfg.codegen
    need(c.method in METHODS, "codegen.method",
         f"must be one of {', '.join(repr(m) for m in METHODS)} (got {c.method!r})")
    need(c.numeric_type in ("float32", "float64", "fixed"), "codegen.numeric_type",
         f"must be \"float32\", \"float64\" or \"fixed\" (got {c.numeric_type!r})")
    fx = cfg.fixed
    need(fx.word_length in (16, 32), "codegen.fixed.word_length", f"must be 16 or 32 (got {fx.word_length})")
    need(fx.accumulator in (32, 64), "codegen.fixed.accumulator", f"must be 32 or 64 (got {fx.accumulator})")
    need(fx.rounding in ("nearest-even", "floor"), "codegen.fixed.rounding",
         f"must be \"nearest-even\" or \"floor\" (got {fx.rounding!r})")
    need(fx.overflow == "saturate", "codegen.fixed.overflow", f"must be \"saturate\" (got {fx.overflow!r})")
    for key in ("y_range", "r_range"):
        lo_hi = getattr(fx, key)
        if not lo_hi:
            continue
        need(len(lo_hi) == 2 and lo_hi[0] < lo_hi[1], f"codegen.fixed.{key}",
             f"must be [low, high] with low < high (got {list(lo_hi)!r})")
        need(max(abs(lo_hi[0]), abs(lo_hi[1])) <= 1e12, f"codegen.fixed.{key}",
             f"must stay within +-1e12 (got {list(lo_hi)!r})")
    need(not fx.y_range or fx.y_range[0] <= m.y0 <= fx.y_range[1], "model.y0",
         f"{m.y0!r} is outside codegen.fixed.y_range {list(fx.y_range)!r}")
    why = check_c_identifier(c.prefix)
    need(why is None, "codegen.prefix", f"{c.prefix[:40]!r} {why}")
    try:
        check_prefix(c.prefix)
    except RenderError as exc:
        raise _fail(need.where, "codegen.prefix", str(exc)) from None


def _check_simulate(cfg, need: _Need) -> None:
    """[simulate]: the open-loop experiment's input."""
    s = cfg.simulate
    need(s.input in ("step", "prbs", "csv"), "simulate.input",
         f"must be \"step\", \"prbs\" or \"csv\" (got {s.input!r})")
    need(s.duration > 0, "simulate.duration", f"must be > 0 (got {s.duration!r})")
    need(s.csv_signal in ("voltage", "current"), "simulate.csv_signal",
         f"must be \"voltage\" or \"current\" (got {s.csv_signal!r})")
    need(2 <= s.prbs_bits <= 20, "simulate.prbs_bits", f"must be in 2..20 (got {s.prbs_bits})")
    need(s.bit_hold >= 1, "simulate.bit_hold", f"must be >= 1 (got {s.bit_hold})")
    need(s.input != "csv" or s.csv != "", "simulate.csv", "must name a file when simulate.input = \"csv\"")


def _check_t_filter(t: tuple[float, ...], where: str) -> None:
    if t[0] != 1.0:
        raise _fail(where, "gpc.t_filter", f"must be monic: t_filter[0] = 1 (got {list(t)!r})")
    if len(t) > 7:
        # numpy's roots of a high-order repeated root are off by far more than round-off (order 20
        # at 0.9 reads as 1.2), so the stability checks could not be trusted beyond this.
        raise _fail(where, "gpc.t_filter", f"at most 6 roots (got {len(t) - 1})")
    if len(t) > 1:
        import numpy as np

        rho = float(np.max(np.abs(np.roots(t))))
        if not rho < 1.0:
            raise _fail(where, "gpc.t_filter", f"roots must lie inside the unit circle (largest |root| {rho:.6g})")

