"""The campaign spec (TOML): base and design configs, parameter distributions, network cases, design variants.

A spec names what a robustness campaign runs; :func:`load_spec` reads and
checks it (one-line ``FILE: FIELD: reason`` errors, every size bounded)
and designs nothing. The tables::

    [campaign]
    config = "dq250.toml"             # plant, [requirements], [compare] scenarios, default [network]
    design = "dq250_identified.toml"  # the controllers (default: the config's compare.identified_config)
    runs = 100                        # plant draws: one closed-loop run per variant, network case, scenario
    seed = 1                          # draw i: network seed seed + i, parameters from (seed, i, name)
    chunk_runs = 10                   # draws per chunk (the unit of work, of writing and of resuming)
    scenarios = ["step_up_0.01"]      # validation scenario names (default: all of the config's)
    steps, step, scenario_duration    # optional overrides of the config's [compare] scenario fields

    [parameters]                      # Table 1 distributions, each exactly one of:
    beta_e = { uniform = 20 }         #   nominal x (1 + U(-20 %, +20 %))
    K = { normal = 5 }                #   nominal x (1 + N(0, 5 %)), redrawn beyond 3 sigma
    A_t = { values = [7e-4, 8e-4] }   #   one of the listed values, each equally likely

    [[network]]                       # network cases: a name and the keys of a config's [network]
    name = "heavy"                    # (default: one case "base", the config's [network])
    sc_delay = [2, 6]

    [[variant]]                       # design variants (default: one, the design's configured controller)
    name = "tuned"
    controller = "configured"         # a key of make_controllers, or the variant's configured controller
    gpc = { lambda = 0.03 }           # overrides of the design's [gpc], [codegen], [pi]
    grid = { "gpc.lambda" = [0.01, 0.1] }  # every combination, one variant each, named tuned[lambda=0.01]

    [requirements]                    # per-run bounds (default: the config's [requirements])
    final_error_max_pct = 1.0

    [report]
    metrics = ["settling_time_s"]     # metric-vs-parameter figures
    map = ["beta_e", "K_q"]           # the pass/fail map's two parameters

Paths are relative to the spec's folder. Parameters are drawn on the base
config's plant with its effective volumes written out
(:func:`codegen.study.campaign.spread.spread_base`), so ``beta_e`` scales β_e/V in
every chamber, as the spread of ``codegen compare`` does.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from codegen.base.config import Config, ConfigError, PlantParams, identified_path, load_config, parse_config
from codegen.base.errors import CodegenError
from codegen.base.inputs import InputError, read_toml
from codegen.base.limits import LIMITS, limit
from codegen.base.netspec import NetworkError, NetworkSpec, parse_network_table
from codegen.study.campaign.spread import NO_EFFECT
from codegen.study.campaign.validation import ValidationScenario, check_validation, validation_scenarios

__all__ = [
    "SpecError",
    "DISTRIBUTIONS",
    "Distribution",
    "NetworkCase",
    "Variant",
    "CampaignRequirements",
    "ReportSpec",
    "CampaignSpec",
    "load_spec",
    "parse_spec",
]

DISTRIBUTIONS = ("uniform", "normal", "values")
"""Parameter distributions: ±percent uniform, σ in percent (normal, redrawn beyond 3 σ), a list of values."""

NORMAL_TRUNCATE = 3.0
"""A normal draw beyond this many σ is drawn again (so a parameter keeps its sign)."""

_MAX_PCT = 50.0  # as compare.spread.percent: beyond, parameters such as k_b near 0 make the model singular
_NAME = re.compile(r"[A-Za-z0-9_.+-]{1,40}\Z")
_FLOATS = tuple(f.name for f in dataclasses.fields(PlantParams) if f.type in ("float", float))
_POSITIVE = frozenset({"M_v", "beta_e", "K_1", "K_2", "K_q", "V_C", "V_D", "V_t", "C", "D", "M_p", "V_L", "A_t",
                       "K", "k_b", "L", "R", "K_3", "P_S"})
_OVERRIDABLE = ("gpc", "codegen", "pi")  # variant tables: the controller's settings, not the plant or the model
_CAMPAIGN_KEYS = ("config", "design", "runs", "seed", "chunk_runs", "scenarios", "steps", "step",
                  "scenario_duration")
_REQ_KEYS = ("rise_time_max", "overshoot_max_pct", "settling_time_max", "error_time", "error_max_pct",
             "saturated_max_pct", "final_error_max_pct")


class SpecError(CodegenError):
    """A campaign spec is malformed, names what does not exist, or is over a size bound."""


@dataclass(frozen=True)
class Distribution:
    """How one Table 1 parameter is drawn: ``kind`` in :data:`DISTRIBUTIONS` and its ``value`` (or ``values``)."""

    name: str
    kind: str
    value: float = 0.0  # uniform: ±percent; normal: σ in percent
    values: tuple[float, ...] = ()


@dataclass(frozen=True)
class NetworkCase:
    """A named network: delay distributions and losses (a config's ``[network]``)."""

    name: str
    network: NetworkSpec


@dataclass(frozen=True)
class Variant:
    """A design variant: the design config with overrides, and which of its controllers runs."""

    name: str
    controller: str  # a make_controllers key (resolved: "configured" is replaced by the name)
    config: Config
    overrides: tuple[tuple[str, Any], ...]  # ("gpc.lambda", 0.03), ... as given


@dataclass(frozen=True)
class CampaignRequirements:
    """Per-run bounds (inf: not checked); stability is always judged."""

    rise_time_max: float
    overshoot_max_pct: float
    settling_time_max: float
    error_time: float
    error_max_pct: float
    saturated_max_pct: float
    final_error_max_pct: float = math.inf


@dataclass(frozen=True)
class ReportSpec:
    """What the report plots."""

    metrics: tuple[str, ...] = ("settling_time_s", "overshoot_pct")
    map: tuple[str, ...] = ()


@dataclass(frozen=True)
class CampaignSpec:
    """A checked campaign spec: everything a plan needs, nothing designed yet."""

    source: str
    base_source: str  # the base config's file
    base: Config  # plant, scenarios ([compare]), error_time; source = the spec
    design: Config
    runs: int
    seed: int
    chunk_runs: int
    scenarios: tuple[ValidationScenario, ...]
    parameters: tuple[Distribution, ...]
    networks: tuple[NetworkCase, ...]
    variants: tuple[Variant, ...]
    requirements: CampaignRequirements
    report: ReportSpec

    @property
    def n_chunks(self) -> int:
        return -(-self.runs // self.chunk_runs)

    @property
    def rows(self) -> int:
        """Closed-loop runs: draws × variants × network cases × scenarios."""
        return self.runs * len(self.variants) * len(self.networks) * len(self.scenarios)

    def scenario_samples(self) -> int:
        """Samples of one run of every scenario."""
        return sum(sc.build(self.base.T, 0.0).n for sc in self.scenarios)


def _fail(where: str, key: str, reason: str) -> SpecError:
    return SpecError(f"{where}: {key}: {reason}")


def _int(where: str, key: str, v: Any, lo: int, hi: int | None = None) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < lo or (hi is not None and v > hi):
        rng = f">= {lo}" if hi is None else f"in {lo}..{hi}"
        raise _fail(where, key, f"must be an integer {rng} (got {v!r})")
    return v


def _num(where: str, key: str, v: Any, allow_inf: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise _fail(where, key, f"must be a number (got {v!r})")
    v = float(v)
    if math.isnan(v) or (math.isinf(v) and not (allow_inf and v > 0)):
        raise _fail(where, key, f"must be {'a number or inf' if allow_inf else 'finite'} (got {v!r})")
    return v


def _bounded(where: str, key: str, value: int, name: str, what: str = "") -> None:
    if value > limit(name):
        unit = next(lim.unit for lim in LIMITS if lim.field == name)
        raise SpecError(f"{where}: {key}: {what or f'{value:,}'} is over the limit of {limit(name):,} {unit} "
                        f"(README, Limits)")


def _table(where: str, data: dict, key: str) -> dict:
    t = data.get(key, {})
    if not isinstance(t, dict):
        raise _fail(where, key, "must be a table")
    return t


def _name(where: str, key: str, v: Any) -> str:
    if not isinstance(v, str) or not _NAME.match(v):
        raise _fail(where, key, f"must be a name of 1-40 letters, digits, '_', '.', '+', '-' (got {v!r})")
    return v


def load_spec(path: str | Path, default_config: str | Path | None = None) -> CampaignSpec:
    """Read and check a campaign spec.

    Parameters
    ----------
    path : path
        The spec (TOML).
    default_config : path, optional
        The base config when the spec names none (the CLI's ``--config``).

    Raises
    ------
    SpecError, ConfigError
        One line naming the file, the field and the reason.
    """
    path = Path(path)
    try:
        data = read_toml(path, limit("config file"))
    except InputError as exc:
        raise SpecError(str(exc)) from None
    return parse_spec(data, str(path), default_config=default_config)


def parse_spec(data: dict, source: str, default_config: str | Path | None = None) -> CampaignSpec:
    """Check a parsed spec document (see the module docstring); paths relative to ``source``'s folder."""
    where = source
    folder = Path(source).parent
    for key in data:
        if key not in ("campaign", "parameters", "network", "variant", "requirements", "report"):
            raise _fail(where, key, "unknown table (expected campaign, parameters, network, variant, "
                                    "requirements, report)")
    camp = _table(where, data, "campaign")
    for key in camp:
        if key not in _CAMPAIGN_KEYS:
            raise _fail(where, f"campaign.{key}", "unknown key")

    # The configs: base (plant, scenarios, requirements), design (controllers).
    if "config" in camp:
        if not isinstance(camp["config"], str) or not camp["config"]:
            raise _fail(where, "campaign.config", f"must be a file name (got {camp['config']!r})")
        base_path = folder / camp["config"]
    elif default_config is not None:
        base_path = Path(default_config)
    else:
        raise _fail(where, "campaign.config", "missing (the base config)")
    base = load_config(base_path)
    if "design" in camp:
        if not isinstance(camp["design"], str) or not camp["design"]:
            raise _fail(where, "campaign.design", f"must be a file name (got {camp['design']!r})")
        design_path = folder / camp["design"]
    else:
        design_path = identified_path(base_path, base)
    if not design_path.exists():
        raise _fail(where, "campaign.design", f"{design_path} not found (run codegen identify, or name one)")
    design = load_config(design_path)  # validated first: the raw document below is then known good
    design_data = read_toml(design_path, limit("config file"))

    runs = _int(where, "campaign.runs", camp.get("runs", 100), 1)
    _bounded(where, "campaign.runs", runs, "campaign.runs")
    seed = _int(where, "campaign.seed", camp.get("seed", base.network.seed), 0, 2**62)
    chunk_runs = _int(where, "campaign.chunk_runs", camp.get("chunk_runs", 10), 1)
    _bounded(where, "campaign.chunk_runs", chunk_runs, "campaign.chunk_runs")
    chunk_runs = min(chunk_runs, runs)

    # Scenario fields of [compare] the spec may override; the base then names the spec in its errors.
    cmp_over = {}
    for key in ("steps", "step", "scenario_duration"):
        if key in camp:
            v = camp[key]
            if key == "steps":
                if not isinstance(v, list) or not v:
                    raise _fail(where, "campaign.steps", f"must be a non-empty list of sizes in m (got {v!r})")
                cmp_over[key] = tuple(_num(where, "campaign.steps", s) for s in v)
                if any(s <= 0 for s in cmp_over[key]) or len(set(cmp_over[key])) != len(v) or len(v) > 20:
                    raise _fail(where, "campaign.steps", f"sizes must be > 0, distinct, at most 20 (got {v!r})")
            else:
                cmp_over[key] = _num(where, f"campaign.{key}", v)
                if cmp_over[key] <= 0 if key == "step" else cmp_over[key] < 2 * base.T:
                    raise _fail(where, f"campaign.{key}", f"out of range (got {v!r})")
    if "scenario_duration" in cmp_over and cmp_over["scenario_duration"] / base.T > limit("compare.scenario_duration"):
        raise _fail(where, "campaign.scenario_duration", f"{cmp_over['scenario_duration']!r} s is over the limit "
                    f"of {limit('compare.scenario_duration'):,} samples (README, Limits)")

    req = _requirements(where, _table(where, data, "requirements"), base)
    base = dataclasses.replace(
        base, source=where, compare=dataclasses.replace(base.compare, **cmp_over),
        requirements=dataclasses.replace(base.requirements, error_time=req.error_time))
    try:
        check_validation(base, design)
    except CodegenError as exc:
        raise SpecError(str(exc)) from None
    scenarios = _scenarios(where, camp, base)

    parameters = _parameters(where, _table(where, data, "parameters"), base.plant)
    networks = _networks(where, data.get("network", None), base, design, folder)
    variants = _variants(where, data.get("variant", None), design, design_data, str(design_path))
    for case in networks:
        for v in variants:
            g = v.config.gpc
            net = case.network
            if net.max_round_trip > g.d_max or net.min_round_trip < g.d_min:
                raise _fail(where, f"network.{case.name}",
                            f"round trip {net.min_round_trip}..{net.max_round_trip} samples leaves variant "
                            f"{v.name}'s table d = {g.d_min}..{g.d_max}")
    report = _report(where, _table(where, data, "report"), parameters)
    spec = CampaignSpec(source=where, base_source=str(base_path), base=base, design=design, runs=runs, seed=seed, chunk_runs=chunk_runs,
                        scenarios=scenarios, parameters=parameters, networks=networks, variants=variants,
                        requirements=req, report=report)
    _bounded(where, "campaign.runs", spec.rows, "campaign closed-loop runs",
             f"{runs:,} draws x {len(variants)} variants x {len(networks)} network cases x {len(scenarios)} "
             f"scenarios = {spec.rows:,} closed-loop runs")
    per_length: dict[int, int] = {}
    for sc in scenarios:
        n = sc.build(base.T, 0.0).n
        per_length[n] = per_length.get(n, 0) + n
    batch = chunk_runs * len(networks) * max(per_length.values())
    _bounded(where, "campaign.chunk_runs", batch, "campaign batch",
             f"{chunk_runs:,} draws x {len(networks)} network cases x {max(per_length.values()):,} samples = "
             f"a batch of {batch:,} run-samples, which")
    return spec


def _requirements(where: str, table: dict, base: Config) -> CampaignRequirements:
    b = base.requirements
    vals = {k: getattr(b, k) for k in _REQ_KEYS if hasattr(b, k)}
    for key, v in table.items():
        if key not in _REQ_KEYS:
            why = ("judged over plants and runs by codegen compare; a campaign judges each run"
                   if key in ("robust_overshoot_max_pct", "robust_settling_max", "speedup_min") else "unknown key")
            raise _fail(where, f"requirements.{key}", why)
        vals[key] = _num(where, f"requirements.{key}", v, allow_inf=True)
        if vals[key] < 0:
            raise _fail(where, f"requirements.{key}", f"must be >= 0 (got {v!r})")
    return CampaignRequirements(**vals)


def _scenarios(where: str, camp: dict, base: Config) -> tuple[ValidationScenario, ...]:
    allsc = validation_scenarios(base)
    names = camp.get("scenarios", None)
    if names is None:
        return allsc
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise _fail(where, "campaign.scenarios", f"must be a non-empty list of scenario names (got {names!r})")
    by = {sc.name: sc for sc in allsc}
    for n in names:
        if n not in by:
            raise _fail(where, "campaign.scenarios", f"no scenario {n!r} (the config's: {', '.join(by)})")
    if len(set(names)) != len(names):
        raise _fail(where, "campaign.scenarios", "names a scenario twice")
    return tuple(by[n] for n in names)


def _parameters(where: str, table: dict, plant: PlantParams) -> tuple[Distribution, ...]:
    out = []
    for name, body in table.items():
        key = f"parameters.{name}"
        if name not in _FLOATS:
            raise _fail(where, key, "is not a numeric Table 1 parameter")
        if name in NO_EFFECT:
            raise _fail(where, key, "does not enter the simulated plant (draw the quantities it is derived from)")
        if not isinstance(body, dict) or len(body) != 1:
            raise _fail(where, key, "must be a table of exactly one of uniform = PCT, normal = PCT, "
                                    "values = [...]")
        (kind, v), = body.items()
        if kind not in DISTRIBUTIONS:
            raise _fail(where, f"{key}.{kind}", f"unknown distribution (expected one of {', '.join(DISTRIBUTIONS)})")
        if kind == "values":
            if not isinstance(v, list) or not v or len(v) > 1000:
                raise _fail(where, f"{key}.values", f"must be a list of 1-1000 numbers (got {v!r})")
            vals = tuple(_num(where, f"{key}.values", x) for x in v)
            lo_ok = (lambda x: x > 0) if name in _POSITIVE else (lambda x: x >= 0)
            if not all(lo_ok(x) for x in vals):
                raise _fail(where, f"{key}.values", f"must be {'> 0' if name in _POSITIVE else '>= 0'} (got {v!r})")
            out.append(Distribution(name, kind, values=vals))
            continue
        pct = _num(where, f"{key}.{kind}", v)
        reach = pct * (NORMAL_TRUNCATE if kind == "normal" else 1.0)
        if pct < 0 or reach > _MAX_PCT:
            raise _fail(where, f"{key}.{kind}", f"must be >= 0 and reach at most ±{_MAX_PCT:g} % "
                        f"({'3 sigma' if kind == 'normal' else 'the range'}); larger draws bring parameters such "
                        f"as k_b near 0, where the model is singular (got {v!r})")
        if getattr(plant, name) == 0.0 and pct > 0:
            raise _fail(where, f"{key}.{kind}", "the nominal value is 0: a relative spread keeps it 0; give values")
        out.append(Distribution(name, kind, value=pct))
    return tuple(out)


def _networks(where: str, cases: Any, base: Config, design: Config, folder: Path) -> tuple[NetworkCase, ...]:
    if cases is None:
        return (NetworkCase("base", base.network),)
    if not isinstance(cases, list) or not cases or not all(isinstance(c, dict) for c in cases):
        raise _fail(where, "network", "must be an array of tables [[network]], each with a name")
    _bounded(where, "network", len(cases), "campaign network cases")
    out, seen = [], set()
    for i, case in enumerate(cases):
        name = _name(where, f"network[{i}].name", case.get("name"))
        if name in seen:
            raise _fail(where, f"network[{i}].name", f"{name!r} names a case twice")
        seen.add(name)
        body = {k: v for k, v in case.items() if k != "name"}
        if "seed" in body:
            raise _fail(where, f"network.{name}.seed", "the seed of run i is campaign.seed + i in every case")
        try:
            # As a config's [network] of the design: the default ranges split its d_M, the round trip must fit
            # its table (and every variant's, checked once the variants are known).
            spec = parse_network_table(body, f"{where}: network case {name}", design.gpc.d_min, design.gpc.d_max,
                                       folder)
        except NetworkError as exc:
            raise SpecError(str(exc)) from None
        out.append(NetworkCase(name, spec))
    return tuple(out)


def _merge(doc: dict, table: str, key: str, value: Any) -> None:
    doc.setdefault(table, {})
    if not isinstance(doc[table], dict):
        doc[table] = {}
    doc[table][key] = value


def _variants(where: str, items: Any, design: Config, design_data: dict, design_source: str) -> tuple[Variant, ...]:
    from codegen.study.closedloop import configured_controller_name

    if items is None:
        items = [{"name": configured_controller_name(design)}]
    if not isinstance(items, list) or not items or not all(isinstance(v, dict) for v in items):
        raise _fail(where, "variant", "must be an array of tables [[variant]], each with a name")
    out: list[Variant] = []
    seen: set[str] = set()
    for i, item in enumerate(items):
        name = _name(where, f"variant[{i}].name", item.get("name"))
        vwhere = f"variant.{name}"
        for key in item:
            if key not in ("name", "controller", "grid") + _OVERRIDABLE:
                raise _fail(where, f"{vwhere}.{key}", f"unknown key (a variant sets name, controller, grid and "
                                                       f"overrides of [{'], ['.join(_OVERRIDABLE)}])")
        controller = item.get("controller", "configured")
        if not isinstance(controller, str):
            raise _fail(where, f"{vwhere}.controller", f"must be a controller name (got {controller!r})")
        fixed: list[tuple[str, Any]] = []
        for table in _OVERRIDABLE:
            body = item.get(table, {})
            if not isinstance(body, dict):
                raise _fail(where, f"{vwhere}.{table}", "must be a table")
            fixed += [(f"{table}.{k}", v) for k, v in body.items()]
        grid = item.get("grid", {})
        if not isinstance(grid, dict):
            raise _fail(where, f"{vwhere}.grid", "must be a table of \"table.key\" = [values]")
        axes = []
        for gk, values in grid.items():
            table, _, key = gk.partition(".")
            if table not in _OVERRIDABLE or not key:
                raise _fail(where, f"{vwhere}.grid.{gk}", f"must name a key of [{'], ['.join(_OVERRIDABLE)}] as "
                                                          f"\"table.key\"")
            if not isinstance(values, list) or not values:
                raise _fail(where, f"{vwhere}.grid.{gk}", "must be a non-empty list of values")
            axes.append((gk, values))
        combos = list(itertools.product(*[vals for _, vals in axes])) if axes else [()]
        _bounded(where, "variant", len(out) + len(combos), "campaign variants")
        for combo in combos:
            over = fixed + [(gk, v) for (gk, _), v in zip(axes, combo)]
            vname = name if not axes else name + "[" + ",".join(
                f"{gk.partition('.')[2]}={_short(v)}" for (gk, _), v in zip(axes, combo)) + "]"
            if vname in seen:
                raise _fail(where, f"{vwhere}.name", f"{vname!r} names a variant twice")
            seen.add(vname)
            doc = {k: (dict(v) if isinstance(v, dict) else v) for k, v in design_data.items()}
            for dotted, v in over:
                table, _, key = dotted.partition(".")
                _merge(doc, table, key, v)
            try:
                cfg = parse_config(doc, source=design_source) if over else design
            except ConfigError as exc:
                msg = str(exc)
                prefix = design_source + ": "
                raise SpecError(f"{where}: {vwhere}: {msg[len(prefix):] if msg.startswith(prefix) else msg}") from None
            resolved = configured_controller_name(cfg) if controller == "configured" else controller
            out.append(Variant(name=vname, controller=resolved, config=cfg, overrides=tuple(over)))
    from codegen.study.closedloop import CONTROLLER_NAMES

    for v in out:
        known = CONTROLLER_NAMES + ("gpc_tuned",)
        if v.controller not in known:
            raise _fail(where, f"variant.{v.name}.controller",
                        f"no controller {v.controller!r} (one of {', '.join(known)}, or \"configured\")")
    return tuple(out)


def _short(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, list):
        return "(" + " ".join(_short(x) for x in v) + ")"
    return str(v)


def _report(where: str, table: dict, parameters: tuple[Distribution, ...]) -> ReportSpec:
    from codegen.study.campaign.metrics import METRICS

    for key in table:
        if key not in ("metrics", "map"):
            raise _fail(where, f"report.{key}", "unknown key (metrics, map)")
    metrics = table.get("metrics", list(ReportSpec.metrics))
    if not isinstance(metrics, list) or not all(m in METRICS for m in metrics) or len(metrics) > len(METRICS):
        raise _fail(where, "report.metrics", f"must be a list of metric names among {', '.join(METRICS)} "
                                             f"(got {metrics!r})")
    names = [p.name for p in parameters]
    default_map = names[:2] if len(names) >= 2 else []
    mp = table.get("map", default_map)
    if not isinstance(mp, list) or (mp and (len(mp) != 2 or mp[0] == mp[1] or not all(m in names for m in mp))):
        raise _fail(where, "report.map", f"must name two different drawn parameters among {', '.join(names) or '(none)'}"
                                         f" (got {mp!r})")
    return ReportSpec(metrics=tuple(metrics), map=tuple(mp))
