"""Design configuration: the TOML schema, its parsing and defaults.

A configuration describes one design: the plant (Table 1 of the paper), the
sample time, the model the GPC is designed on, the horizons and weights, the
network-delay range, the actuator limits and the code-generation options.
Every field is checked (types here, ranges in :mod:`codegen.base.config_checks`);
a bad file raises :class:`ConfigError` whose message names the file, the field
and the reason on one line. :mod:`codegen.base.config_toml` writes a config back.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from codegen.base.config_checks import RangeError, check_ranges
from codegen.base.errors import CodegenError
from codegen.base.inputs import InputError, read_toml
from codegen.base.limits import LimitError, check_config_limits, limit
from codegen.base.required import missing_required

if TYPE_CHECKING:
    from codegen.base.canspec import CanSpec

__all__ = [
    "ConfigError",
    "PlantParams",
    "ModelSpec",
    "IdentSpec",
    "IdentDataSpec",
    "GpcSpec",
    "ActuatorSpec",
    "CodegenSpec",
    "SimulateSpec",
    "SpreadSpec",
    "RequirementsSpec",
    "TuneSpec",
    "Config",
    "load_config",
    "parse_config",
    "paper_horizons",
    "DEFAULT_CONFIG",
    "TOML_NAMES",
    "identified_path",
]

DEFAULT_CONFIG = Path("configs/dq250.toml")

class ConfigError(CodegenError):
    """A configuration file is malformed or describes an impossible design."""


@dataclass(frozen=True)
class PlantParams:
    """Valve–clutch parameters of Table 1 (SI units).

    ``omega_1..3`` are the break frequencies as Table 1 lists them.  They are
    not self-consistent with the physical parameters; ``omega_source`` says
    which wins: ``"derived"`` keeps the listed volumes (ω follow from their
    definitions), ``"listed"`` rescales V_C, V_D, V_t so that
    β_e K_1/V_C = ω_1, β_e K_2/V_D = ω_2 and β_e K_ce/V_t = ω_3.

    ``clutch_flow`` is the sign of Q_L = K_3 (P_R − P_L) in the main-chamber
    continuity: ``"leaves_main"`` (default) subtracts it in both phases, so oil
    that enters the clutch leaves the main chamber; ``"literal"`` reads eq. (6)
    as printed (+Q_L in the discharging phase), which creates oil and makes
    the discharging phase unstable.  It exists to show that.
    """

    K_e: float = 1000.0
    M_v: float = 25e-3
    beta_e: float = 1.6e9
    omega_1: float = 1.17e6
    omega_2: float = 5.42e7
    omega_3: float = 1.04e6
    K_C: float = 7.58e-11
    K_D: float = 7.58e-11
    K_1: float = 5.50e-10
    K_2: float = 3.52e-9
    K_q: float = 5.3418
    w: float = 3e-3
    P_S: float = 1e6
    P_T: float = 0.0
    K_l: float = 2e-9
    K_3: float = 1.26e-8
    V_C: float = 7.53e-8
    V_D: float = 1.04e-7
    V_t: float = 3.2e-4
    C: float = 3.66e-5
    D: float = 2.94e-5
    alpha: float = 2e-5
    M_p: float = 0.5
    V_L: float = 2.51e-5
    A_t: float = 7.75e-4
    K: float = 900.0
    B_f: float = 0.0
    k_a: float = 0.005
    k_b: float = 0.01
    L: float = 0.01
    R: float = 0.2
    omega_source: str = "derived"
    clutch_flow: str = "leaves_main"

    @property
    def K_ce(self) -> float:
        """Equivalent flow-pressure coefficient K_C + K_l of the main volume."""
        return self.K_C + self.K_l

    def derived_omegas(self) -> tuple[float, float, float]:
        """Break frequencies from their definitions in Section 2.2."""
        return (
            self.beta_e * self.K_1 / self.V_C,
            self.beta_e * self.K_2 / self.V_D,
            self.beta_e * self.K_ce / self.V_t,
        )

    def effective_volumes(self) -> tuple[float, float, float]:
        """(V_C, V_D, V_t) the simulator uses, after ``omega_source``."""
        if self.omega_source == "listed":
            return (
                self.beta_e * self.K_1 / self.omega_1,
                self.beta_e * self.K_2 / self.omega_2,
                self.beta_e * self.K_ce / self.omega_3,
            )
        return (self.V_C, self.V_D, self.V_t)

    def omega_notes(self, rel_tol: float = 0.01) -> tuple[str, ...]:
        """The Table 1 inconsistency in one line (empty when the listed ω agree with their definitions)."""
        listed = (self.omega_1, self.omega_2, self.omega_3)
        bad = [(i + 1, lst, der) for i, (lst, der) in enumerate(zip(listed, self.derived_omegas()))
               if abs(lst - der) > rel_tol * abs(der)]
        if not bad:
            return ()
        parts = ", ".join(f"omega_{i} {lst:.3g} vs {der:.3g} rad/s" for i, lst, der in bad)
        return (f"plant: the listed break frequencies disagree with their definitions ({parts}); using the "
                f"{self.omega_source} values; set plant.omega_source to choose and silence this",)

    def omega_warnings(self, rel_tol: float = 0.01) -> list[str]:
        """One message per listed break frequency that disagrees with its definition."""
        out = []
        names = ("omega_1 = beta_e*K_1/V_C", "omega_2 = beta_e*K_2/V_D", "omega_3 = beta_e*K_ce/V_t")
        listed = (self.omega_1, self.omega_2, self.omega_3)
        for name, lst, der in zip(names, listed, self.derived_omegas()):
            if abs(lst - der) > rel_tol * abs(der):
                used = "derived" if self.omega_source == "derived" else "listed"
                out.append(
                    f"plant: listed {name.split(' ')[0]} = {lst:.3g} rad/s disagrees with "
                    f"{name} = {der:.3g} rad/s (ratio {der / lst:.3g}); using the {used} value "
                    f"(plant.omega_source = \"{self.omega_source}\")"
                )
        return out


@dataclass(frozen=True)
class ModelSpec:
    """The discrete model the GPC is designed on.

    Convention: A(q⁻¹) y(k) = q^(-d) B(q⁻¹) u(k-1), A monic, B = b0 + b1 q⁻¹ + …
    ``u0``/``y0`` is the operating point an identified model was fitted
    around (the incremental GPC needs it only to start bumplessly).
    """

    source: str = "paper"
    A: tuple[float, ...] = (1.0, -1.781, 0.8039)
    B: tuple[float, ...] = (3.312e-5, 1.22e-4)
    y_unit: str = "m"
    u_unit: str = "V"
    u0: float = 0.0
    y0: float = 0.0

    @property
    def na(self) -> int:
        return len(self.A) - 1

    @property
    def nb(self) -> int:
        return len(self.B) - 1


@dataclass(frozen=True)
class IdentSpec:
    """PRBS identification experiment on the simulator (``codegen identify``)."""

    u0: float = 0.08
    amplitude: float = 0.004
    prbs_bits: int = 10
    bit_hold: int = 3
    na: int = 2
    nb: int = 2
    nk: int = 1
    settle_time: float = 0.5
    validation_seed: int = 7


@dataclass(frozen=True)
class IdentDataSpec:
    """``[identification.data]``: the channels of a bench recording (``codegen identify --data``).

    ``split`` is the fraction of a single recording used for estimation (the first part).
    """

    t: str = "t"
    u: str = "u"
    y: str = "y"
    split: float = 0.5


@dataclass(frozen=True)
class GpcSpec:
    """GPC horizons, weights and the network-delay range.

    For a delay d, the horizons are hi = d + hi_after_delay and
    hp = d + hp_after_delay (the paper: hi = d + 1, hp = hc + d).
    The reference trajectory is w(k) = y(k), w(k+j) = a·w(k+j-1) + (1-a)·r(k)
    with a = ``reference_alpha`` (0: the setpoint itself).
    ``horizon_rule = "paper"`` fixes hc = na + 1, hi = d + 1, hp = d + hc;
    ``"free"`` takes hc, hi_after_delay and hp_after_delay as given.
    ``t_filter`` is the observer polynomial T(q⁻¹) (Clarke, Mohtadi & Tuffs).
    """

    d_min: int = 0
    d_max: int = 12
    hc: int = 3
    hi_after_delay: int = 1
    hp_after_delay: int = 3
    lam: float = 1e-4
    reference_alpha: float = 0.0
    lambda_average: float = -1.0
    lambda_identification: float = -1.0
    lambda_scheduled: float = -1.0
    schedule_window: int = 10
    schedule_tau: str = "message"
    # "paper": hc = na + 1, hi = d + 1, hp = d + hc (Section 3); "free": as given.
    horizon_rule: str = "paper"
    # Observer polynomial T(q⁻¹), monic, roots inside the unit circle; (1.0,) is no filter.
    t_filter: tuple[float, ...] = (1.0,)
    # Buffered method: the receiver's constant delay d_b (-1: the network's
    # sensor delay bound) and the delay of its single design row (-1: d_b +
    # half the actuator delay range, a half rounded up).
    buffer_delay: int = -1
    buffered_design_delay: int = -1
    lambda_buffered: float = -1.0


@dataclass(frozen=True)
class PiSpec:
    """PI baseline: lambda tuning on a first-order approximation of the model.

    Ti = τ (the dominant time constant of the model), Kp = τ / (K·τ_cl) with
    K the DC gain and τ_cl = ``tau_cl_factor``·τ the desired closed-loop
    time constant. ``kp``/``ti`` > 0 override the rule.
    """

    tau_cl_factor: float = 1.0
    kp: float = -1.0
    ti: float = -1.0


@dataclass(frozen=True)
class CompareSpec:
    """The closed-loop comparison of ``codegen compare``.

    ``steps`` (m, each > 0) and ``scenario_duration`` (s) set the validation
    scenarios the requirements are judged on: a step up and a step down of
    each size from the operating point, a ramp and a sequence, every
    setpoint held ``scenario_duration`` (see :mod:`codegen.study.campaign.validation`).
    """

    scenario: str = "step"
    step: float = 0.01
    duration: float = 0.3
    runs: int = 20
    steps: tuple[float, ...] = (0.01, 0.05, 0.1, 0.2)
    scenario_duration: float = 1.0
    # The identified design (codegen identify's output, codegen tune's input and output), relative to
    # this config's folder; "" means "<this config's name>_identified.toml" beside it.
    identified_config: str = ""


@dataclass(frozen=True)
class SpreadSpec:
    """Plant spread of ``codegen compare``: Table 1 parameters varied by ±``percent``.

    ``one_at_a_time`` gives 2·n plants (each parameter low and high, the
    others nominal), ``corners`` the 2ⁿ plants with every parameter at an end.
    """

    parameters: tuple[str, ...] = ("K_q", "beta_e", "K", "A_t")
    percent: float = 20.0
    one_at_a_time: bool = True
    corners: bool = True
    runs: int = 20


@dataclass(frozen=True)
class RequirementsSpec:
    """Closed-loop requirements judged by ``codegen compare`` (a bound of inf is not checked).

    Step metrics per scenario segment: 10–90 % rise time, overshoot and 2 %
    settling time (worst over the runs for overshoot, mean for rise and
    settling), the error ``error_time`` s after each setpoint change (worst
    run, % of the step), the share of samples at a voltage limit (worst run);
    over the spread plants: stability, worst overshoot and worst mean
    settling; and the settling speed-up over the best of PI and Smith.
    """

    rise_time_max: float = 0.035
    overshoot_max_pct: float = 2.0
    settling_time_max: float = 0.070
    error_time: float = 0.3
    error_max_pct: float = 0.01
    saturated_max_pct: float = 0.0
    robust_overshoot_max_pct: float = 10.0
    robust_settling_max: float = 0.150
    speedup_min: float = 2.5


@dataclass(frozen=True)
class TuneSpec:
    """The search space of ``codegen tune`` (the buffered method with a T-filter).

    Every list is a grid axis. ``t_root``/``t_order``: T = (1 − root·q⁻¹)^order;
    ``buffer_delay``: d_b values (-1: the network's sensor delay bound);
    ``design_delay_offset``: d − d_b of the design row. Stage 1 screens the
    grid of (hp_after_delay, lambda, t_root, t_order) at the first hc, d_b
    and offset; stage 2 varies hc, d_b and the offset around the
    ``neighbourhood`` best; both on the nominal plant with ``screen_runs``
    seeds. The ``finalists`` best are then judged on the full validation
    and the spread.
    """

    hc: tuple[float, ...] = (2.0, 1.0, 3.0)
    hp_after_delay: tuple[float, ...] = (20.0, 30.0, 50.0, 80.0)
    lam: tuple[float, ...] = (0.01, 0.03, 0.1, 0.3, 1.0)
    t_root: tuple[float, ...] = (0.8, 0.85, 0.9, 0.93, 0.95)
    t_order: tuple[float, ...] = (2.0, 1.0, 3.0)
    buffer_delay: tuple[float, ...] = (-1.0,)
    design_delay_offset: tuple[float, ...] = (2.0, 0.0, 1.0, 3.0, 4.0)
    screen_runs: int = 4
    neighbourhood: int = 4
    finalists: int = 3


@dataclass(frozen=True)
class ActuatorSpec:
    """Saturation limits of the valve voltage."""

    u_min: float = 0.0
    u_max: float = 12.0


@dataclass(frozen=True)
class CodegenSpec:
    """Options for the generated C."""

    numeric_type: str = "float32"
    prefix: str = "clutch_gpc"
    method: str = "gain_scheduled"


@dataclass(frozen=True)
class FixedSpec:
    """``[codegen.fixed]``: the fixed-point target (``numeric_type = "fixed"``; formats in codegen.design.fixed_formats)."""

    word_length: int = 32
    accumulator: int = 64
    rounding: str = "nearest-even"
    overflow: str = "saturate"
    # The sensor's and the setpoint's stated ranges [low, high] (inputs outside are rejected); empty:
    # y0 -+ twice what the actuator range moves y at the model's DC gain (codegen.design.fixed_formats.signal_ranges).
    y_range: tuple = ()
    r_range: tuple = ()


@dataclass(frozen=True)
class SimulateSpec:
    """Open-loop experiment for ``codegen simulate``."""

    input: str = "step"
    u_initial: float = 0.02
    u_final: float = 0.08
    step_time: float = 0.05
    duration: float = 0.4
    prbs_low: float = 0.02
    prbs_high: float = 0.08
    prbs_bits: int = 7
    bit_hold: int = 20
    csv: str = ""
    csv_signal: str = "voltage"


@dataclass(frozen=True)
class Config:
    """A validated design configuration."""

    plant: PlantParams = field(default_factory=PlantParams)
    T: float = 1e-3
    model: ModelSpec = field(default_factory=ModelSpec)
    identification: IdentSpec = field(default_factory=IdentSpec)
    # Left out of repr: the campaign digest is the repr of the config, and recordings do not change a campaign.
    ident_data: IdentDataSpec = field(default_factory=IdentDataSpec, repr=False)
    gpc: GpcSpec = field(default_factory=GpcSpec)
    actuator: ActuatorSpec = field(default_factory=ActuatorSpec)
    codegen: CodegenSpec = field(default_factory=CodegenSpec)
    fixed: FixedSpec = field(default_factory=FixedSpec)
    simulate: SimulateSpec = field(default_factory=SimulateSpec)
    pi: PiSpec = field(default_factory=PiSpec)
    compare: CompareSpec = field(default_factory=CompareSpec)
    spread: SpreadSpec = field(default_factory=SpreadSpec)
    requirements: RequirementsSpec = field(default_factory=RequirementsSpec)
    tune: TuneSpec = field(default_factory=TuneSpec)
    network: Any = None
    source: str = "<config>"
    # One-line warnings about the config itself (the Table 1 ω inconsistency), said once per run.
    notes: tuple[str, ...] = ()
    # The validated [can] message set, None without one (codegen.network.can_frames.can_spec_of_config
    # then takes the default). Left out of == and repr: config_to_toml does not write it, and the
    # campaign digest is the repr of the config, so neither changes with it.
    can: CanSpec | None = field(default=None, compare=False, repr=False)


# --- parsing ---------------------------------------------------------------

TOML_NAMES = {"lam": "lambda"}  # Python field name -> TOML key
_PY_NAMES = {v: k for k, v in TOML_NAMES.items()}


def _fail(where: str, key: str, reason: str) -> ConfigError:
    return ConfigError(f"{where}: {key}: {reason}")


def _coerce(where: str, key: str, value: Any, default: Any, allow_inf: bool = False) -> Any:
    """Check ``value`` against the type of the field's default (``allow_inf``: +inf is a number too)."""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise _fail(where, key, f"must be true or false (got {value!r})")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise _fail(where, key, f"must be an integer (got {value!r})")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise _fail(where, key, f"must be a number (got {value!r})")
        value = float(value)
        if not math.isfinite(value) and not (allow_inf and value == math.inf):
            raise _fail(where, key, f"must be finite (got {value!r})")
        return value
    if isinstance(default, str):
        if not isinstance(value, str):
            raise _fail(where, key, f"must be a string (got {value!r})")
        return value
    if isinstance(default, tuple) and default and isinstance(default[0], str):
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise _fail(where, key, f"must be a list of strings (got {value!r})")
        return tuple(value)
    if isinstance(default, tuple):
        if not isinstance(value, list) or not value:
            raise _fail(where, key, f"must be a non-empty list of numbers (got {value!r})")
        out = []
        for v in value:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise _fail(where, key, f"must hold finite numbers only (got {v!r})")
            out.append(float(v))
        return tuple(out)
    raise TypeError(f"unsupported default type for {key}")  # pragma: no cover


def _build(cls, table: Any, where: str, prefix: str, overrides: dict | None = None):
    if not isinstance(table, dict):
        raise _fail(where, prefix, "must be a table")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, value in table.items():
        name = _PY_NAMES.get(key, key)
        if name not in fields or (overrides and name in overrides):
            raise _fail(where, f"{prefix}.{key}", "unknown key")
        f = fields[name]
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        # A requirement bound of inf is "not checked".
        kwargs[name] = _coerce(where, f"{prefix}.{key}", value, default, allow_inf=cls is RequirementsSpec)
    return cls(**kwargs)


def parse_config(data: dict, source: str = "<config>") -> Config:
    """Validate a parsed TOML document and return a :class:`Config`.

    Raises
    ------
    ConfigError
        On the first field that is unknown, of the wrong type or out of range.
    """
    where = source
    missing = missing_required(data)
    if missing:
        raise ConfigError(f"{where}: {missing}")
    known = {"plant", "sampling", "model", "identification", "gpc", "actuator", "codegen", "simulate",
             "pi", "compare", "network", "can", "requirements", "tune"}
    for key in data:
        if key not in known:
            raise _fail(where, key, f"unknown table (expected one of: {', '.join(sorted(known))})")
    sampling = data.get("sampling", {})
    if not isinstance(sampling, dict):
        raise _fail(where, "sampling", "must be a table")
    for key in sampling:
        if key != "T":
            raise _fail(where, f"sampling.{key}", "unknown key")
    T = _coerce(where, "sampling.T", sampling.get("T", 1e-3), 1.0)
    cfg = Config(
        plant=_build(PlantParams, data.get("plant", {}), where, "plant"),
        T=T,
        model=_build(ModelSpec, data.get("model", {}), where, "model"),
        identification=_build(IdentSpec, _without(data.get("identification", {}), "data"), where, "identification"),
        ident_data=_build(IdentDataSpec, _table(data.get("identification", {}), "data"), where,
                          "identification.data"),
        gpc=_gpc_with_defaults(data.get("gpc", {}), data.get("model", {}), where),
        actuator=_build(ActuatorSpec, data.get("actuator", {}), where, "actuator"),
        codegen=_build(CodegenSpec, _without(data.get("codegen", {}), "fixed"), where, "codegen"),
        fixed=_build(FixedSpec, _table(data.get("codegen", {}), "fixed"), where, "codegen.fixed"),
        simulate=_build(SimulateSpec, data.get("simulate", {}), where, "simulate"),
        pi=_build(PiSpec, data.get("pi", {}), where, "pi"),
        compare=_build(CompareSpec, _without(data.get("compare", {}), "spread"), where, "compare"),
        spread=_build(SpreadSpec, _table(data.get("compare", {}), "spread"), where, "compare.spread"),
        requirements=_build(RequirementsSpec, data.get("requirements", {}), where, "requirements"),
        tune=_build(TuneSpec, data.get("tune", {}), where, "tune"),
        source=source,
    )
    try:
        check_ranges(cfg, where)
    except RangeError as exc:
        raise ConfigError(str(exc)) from None
    try:
        check_config_limits(cfg, where)
    except LimitError as exc:
        raise ConfigError(str(exc)) from None
    if "omega_source" not in _table(data, "plant"):
        cfg = dataclasses.replace(cfg, notes=cfg.plant.omega_notes())
    from codegen.base.netspec import NetworkError, parse_network_table

    base = Path(source).parent if source != "<config>" else Path(".")
    try:
        net = parse_network_table(data.get("network", {}), where, cfg.gpc.d_min, cfg.gpc.d_max, base)
    except NetworkError as exc:
        raise ConfigError(str(exc)) from None
    cfg = dataclasses.replace(cfg, network=net)
    if cfg.gpc.buffer_delay == -1:
        sc_hi = max(net.trace_sc) if net.distribution == "trace" else net.sc_delay[1]
        if sc_hi > 1000:
            raise _fail(where, "network.sc_delay", f"the buffered method's automatic d_b = {sc_hi} (the "
                        f"sensor delay bound) exceeds 1000 samples; set gpc.buffer_delay")
    if "can" in data:
        from codegen.base.canspec import CanError
        from codegen.base.can_table import parse_can_table

        try:
            cfg = dataclasses.replace(cfg, can=parse_can_table(data["can"], where, base_dir=base))
        except CanError as exc:
            raise ConfigError(str(exc)) from None
    return cfg


def _without(table: Any, key: str) -> Any:
    return {k: v for k, v in table.items() if k != key} if isinstance(table, dict) else table


def _table(table: Any, key: str) -> Any:
    return table.get(key, {}) if isinstance(table, dict) else {}


def paper_horizons(spec: GpcSpec, na: int) -> GpcSpec:
    """``spec`` with the paper's horizon rule: hc = na + 1, hi = d + 1, hp = d + hc."""
    hc = max(na, 0) + 1
    return dataclasses.replace(spec, horizon_rule="paper", hc=hc, hi_after_delay=1, hp_after_delay=hc)


def _gpc_with_defaults(table: Any, model_table: Any, where: str) -> GpcSpec:
    """hc defaults to na + 1 and hp_after_delay to hc, as in the paper; the paper rule fixes them."""
    spec = _build(GpcSpec, table, where, "gpc")
    table = table if isinstance(table, dict) else {}
    na = len(model_table.get("A", ModelSpec.A)) - 1 if isinstance(model_table, dict) else 2
    hc = spec.hc if "hc" in table else max(na, 0) + 1
    hp = spec.hp_after_delay if "hp_after_delay" in table else hc
    spec = dataclasses.replace(spec, hc=hc, hp_after_delay=hp)
    if spec.horizon_rule == "paper":
        rule = paper_horizons(spec, na)
        for key in ("hc", "hi_after_delay", "hp_after_delay"):
            if getattr(spec, key) != getattr(rule, key):
                raise _fail(where, f"gpc.{key}",
                            f"{getattr(spec, key)} breaks horizon_rule = \"paper\" (hc = na + 1 = {rule.hc}, "
                            f"hi_after_delay = 1, hp_after_delay = hc); set gpc.horizon_rule = \"free\"")
    return spec



def identified_path(config_path: str | Path, cfg: Config) -> Path:
    """Where the identified design of the config at ``config_path`` lives (``compare.identified_config``).

    One rule for ``identify --out``, ``compare`` and ``tune``: the field,
    relative to the config's folder; else the config itself when its model
    is identified; else ``<stem>_identified.toml`` beside it.
    """
    p = Path(config_path)
    if cfg.compare.identified_config:
        return p.parent / cfg.compare.identified_config
    if cfg.model.source == "identified":
        return p  # an identified design is its own: no "<stem>_identified_identified.toml"
    return p.parent / f"{p.stem}_identified.toml"


def load_config(path: str | Path) -> Config:
    """Read and validate a TOML configuration file.

    Raises
    ------
    ConfigError
        If the file cannot be read, is not TOML, or fails validation.
    """
    path = Path(path)
    try:
        data = read_toml(path, limit("config file"))
    except InputError as exc:
        raise ConfigError(str(exc)) from None
    return parse_config(data, source=str(path))
