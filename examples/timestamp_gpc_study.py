"""Does a timestamp-aware GPC make the networked GPC work on the physical simulator?

Run: python examples/timestamp_gpc_study.py   (about 10-20 s)

The paper's three delay methods feed the newest *received* measurement to the
RST law as y(k), even when it is stale and held, so S(q⁻¹) differentiates a
signal that freezes and then jumps. The controller studied here
(``gpc_ts``) uses the frame's sample index instead: it runs the design model
forward with its own commands and corrects the newest measurement by what the
model says happened since it was taken,

    ŷ(k) = y(k − τ) + ym(k) − ym(k − τ),

so the law sees an estimate of y(k) that moves every sample and only steps by
the model error when a frame arrives. The sensor→controller delay is thereby
removed; the GPC is designed for the controller→actuator delay only, taken as
d_ca = the mean age of the command the actuator holds (computed once from a
long realisation of the network spec, with a seed not among the test seeds).

Cases, each a 0.01 m setpoint step over 0.4 s, 20 network seeds (1..20),
nothing tuned per seed:

1. The physical simulator with the identified design
   (configs/dq250_identified.toml). Two horizon settings:
   * the shipped one (hc = 4, hp = d + 4, λ = 10), and
   * a long horizon hp = d + 78 (the longest of identified_gpc_sweep.py),
     because with the shipped horizons the design is slow *on its own model
     without any delay* (10-90 % rise 667 ms), so no delay handling can make
     it fast; hp = d + 78 is the sweep's setting whose nominal design is fast
     (rise 27 ms) without overshoot.
   λ is always the project's rule (codegen.design.lambda_rule.smallest_lambda_without_overshoot,
   with the compare step and the actuator room, as codegen.model.identification uses it):
   over d = 0..12 for the paper's methods, over d = d_ca for gpc_ts.
   ``*_lam5`` rows use λ = 5 instead (stated, not the rule: see ROBUST_LAM).
   ``*_no_net`` rows run the same controller without network delay: the
   ceiling any delay handling can reach.
2. The ARX model (11) as the plant with the paper's design (configs/dq250.toml),
   where the paper's methods work: gpc_ts must not break it.

Columns: rise 10-90 % (ms, median over seeds; "n/a" counts runs that never
reach 90 %), overshoot (% of the step, median and worst), 2 % settling (ms,
median; unsettled runs counted), IAE (mm·s, mean), share of samples at a
voltage limit (%, mean and worst), |final error| (% of the step, mean).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from codegen.study.closedloop import ArxPlant, PhysicalPlant, make_controllers, paper_design, run_closed_loop
from codegen.base.config import load_config
from codegen.law.gpc import GpcController
from codegen.design.rst_table import RstTable
from codegen.design.methods import design_method
from codegen.design.gpc import design_delay
from codegen.network.links import Realisation, realise
from codegen.model.plant import PlantModel
from codegen.model.simulator import Simulator
from codegen.design.lambda_rule import smallest_lambda_without_overshoot

SEEDS = range(1, 21)
DURATION = 0.4  # s
STEP = 0.01  # m
LONG_HP = 78  # hp − d of the long-horizon designs (the sweep's longest)
# Not the rule's λ: the smallest λ on the grid whose hp = d + 78 design for d = 2
# stays stable on its own model for every plant delay 0..6 (the actuator's held
# command age ranges over 0..6); the rule's λ = 0.5 is stable only for 1..3.
# Chosen on the model, not on the physical runs; it overshoots ~4 % nominally.
ROBUST_LAM = 5.0
# Not one of SEEDS: d_ca is a property of the network spec, not of a test run.
SPEC_SEED = 12345


class TimestampGpc:
    """GPC on a model-corrected measurement: ŷ(k) = y(k−τ) + ym(k) − ym(k−τ).

    ym is the design model A ym(k) = B u(k−1−d_ca) driven by the commands this
    controller sent (deviations from u0), so between frames ŷ follows the
    model and the law never sees the hold-and-jump pattern. The inner law is
    the project's GpcController with a single row designed for d_ca; it is
    stepped with τ = 0 and new = True because its input is a fresh estimate.
    """

    # Measurements older than this are corrected from the oldest stored model
    # output; with the default network τ stays below 7, so this never binds.
    HISTORY = 64

    def __init__(self, row, A, B, d_ca: int, *, u_min: float, u_max: float, name: str):
        self.law = GpcController(RstTable.from_rows([row]), u_min=u_min, u_max=u_max,
                                 scheduled=False, name=name)
        self.A, self.B, self.d_ca, self.name = list(A), list(B), int(d_ca), name
        self.reset()

    def reset(self, u0: float = 0.0, y0: float = 0.0) -> None:
        self.law.reset(u0, y0)
        self.u0, self.y0 = float(u0), float(y0)
        self.k = 0
        self.ym = [0.0] * self.HISTORY  # ring, ym(j) at j % HISTORY; zeros = at rest
        self.cmd = [0.0] * (self.d_ca + len(self.B))  # u(k−1)−u0, u(k−2)−u0, …
        self.seen = False
        self.status = 0

    def step(self, y: float, tau: int, new: bool, r: float) -> float:
        k, H = self.k, self.HISTORY
        acc = 0.0
        for i, b in enumerate(self.B):
            acc += b * self.cmd[self.d_ca + i]
        for i in range(1, len(self.A)):
            acc -= self.A[i] * self.ym[(k - i) % H]
        self.ym[k % H] = acc
        self.seen = self.seen or new
        if self.seen:
            age = min(int(tau), H - 1)
            y_hat = y + acc - self.ym[(k - age) % H]
        else:
            # No frame yet: the plant started at rest (y0, ym = 0), so the
            # model alone is the best estimate.
            y_hat = self.y0 + acc
        u = self.law.step(y_hat, 0, True, r)
        self.status = self.law.status
        self.cmd = [u - self.u0] + self.cmd[:-1]
        self.k += 1
        return u


def mean_command_age(cfg) -> int:
    """Mean age of the command the actuator holds, rounded: the ca delay the plant effectively sees.

    Newest-message receivers drop late frames, so this is about 2 samples for
    uniform 0..6, not the raw mean 3.
    """
    _, ca = realise(cfg.network, 100_000, seed=SPEC_SEED).links()
    return int(round(float(ca.age[1000:].mean())))


def rule_lambda(cfg, d_values, hc: int, hp_after: int) -> float:
    """λ by the project's rule, with the compare step and the actuator room around u0."""
    a, m = cfg.actuator, cfg.model
    return smallest_lambda_without_overshoot(m.A, m.B, d_values, hc, cfg.gpc.hi_after_delay, hp_after,
                                             cfg.T, step=STEP, u_room=(a.u_min - m.u0, a.u_max - m.u0))


def paper_methods(cfg, suffix: str = "") -> dict:
    """gpc_average and gpc_scheduled built as codegen.study.closedloop.make_controllers builds them."""
    g, a = cfg.gpc, cfg.actuator
    common = dict(u_min=a.u_min, u_max=a.u_max, window=g.schedule_window, tau_source=g.schedule_tau,
                  d_min=g.d_min, d_max=g.d_max)
    out = {}
    for key, name in (("average", "gpc_average"), ("gain_scheduled", "gpc_scheduled")):
        md = design_method(cfg, key, analyse=False)
        out[name + suffix] = GpcController(md.table, scheduled=md.scheduled, name=name + suffix, **common)
    return out


def timestamp_gpc(cfg, d_ca: int, hc: int, hp_after: int, name: str,
                  lam: float | None = None) -> tuple[TimestampGpc, float]:
    lam = rule_lambda(cfg, [d_ca], hc, hp_after) if lam is None else lam
    row = design_delay(cfg.model.A, cfg.model.B, d_ca, hc, cfg.gpc.hi_after_delay, hp_after, lam, T_s=cfg.T)
    a = cfg.actuator
    return TimestampGpc(row, cfg.model.A, cfg.model.B, d_ca, u_min=a.u_min, u_max=a.u_max, name=name), lam


def metrics(res, y0: float, u_min: float, u_max: float, T: float) -> dict:
    e = (res.y - y0) / STEP  # normalised response, 1 = setpoint
    n = e.size
    above10, above90 = np.flatnonzero(e >= 0.1), np.flatnonzero(e >= 0.9)
    rise = (above90[0] - above10[0]) * T * 1e3 if above90.size else np.nan
    outside = np.flatnonzero(np.abs(e - 1.0) > 0.02)
    settle = np.nan if outside.size and outside[-1] >= n - 1 else \
        ((outside[-1] + 1) * T * 1e3 if outside.size else 0.0)
    at_limit = (res.u <= u_min + 1e-12) | (res.u >= u_max - 1e-12)
    return dict(rise=rise, os=max(e.max() - 1.0, 0.0) * 100, settle=settle,
                iae=np.abs(res.r - res.y).sum() * T * 1e3, sat=at_limit.mean() * 100,
                final=abs(1.0 - e[-1]) * 100)


def fmt_median(values, width: int) -> str:
    v = np.asarray(values)
    ok = v[np.isfinite(v)]
    s = f"{np.median(ok):.0f}" if ok.size else "-"
    if ok.size < v.size:
        s += f" ({v.size - ok.size} n/a)"
    return f"{s:>{width}}"


def table(title: str, rows: dict) -> None:
    print(f"\n{title}")
    print(f"{'controller':<27}{'rise ms':>13}{'overshoot % med/max':>21}{'settle 2% ms':>15}"
          f"{'IAE mm·s':>10}{'at limit % mean/max':>21}{'|e_end| %':>11}")
    for name, ms in rows.items():
        col = {k: [m[k] for m in ms] for k in ms[0]}
        print(f"{name:<27}{fmt_median(col['rise'], 13)}"
              f"{np.median(col['os']):>13.1f} / {np.max(col['os']):<5.1f}"
              f"{fmt_median(col['settle'], 15)}{np.mean(col['iae']):>10.3f}"
              f"{np.mean(col['sat']):>13.1f} / {np.max(col['sat']):<5.1f}{np.mean(col['final']):>11.1f}")


def no_network(n: int) -> Realisation:
    z = np.zeros(n, dtype=np.int64)
    f = np.zeros(n, dtype=bool)
    return Realisation(sc_delay=z, ca_delay=z, sc_lost=f, ca_lost=f)


def run_case(title: str, make_plant, controllers: dict, cfg, no_net: tuple[str, ...] = ()) -> None:
    m, a = cfg.model, cfg.actuator
    n = int(round(DURATION / cfg.T))
    r = np.full(n, m.y0 + STEP)  # the step at k = 0, as codegen compare's "step" scenario
    nets = [realise(cfg.network, n, seed=s) for s in SEEDS]
    rows = {}
    for name, c in controllers.items():
        rows[name] = [metrics(run_closed_loop(make_plant(), c, net, r, m.u0, m.y0), m.y0, a.u_min, a.u_max, cfg.T)
                      for net in nets]
        if name in no_net:
            res = run_closed_loop(make_plant(), c, no_network(n), r, m.u0, m.y0)
            rows[name + "_no_net"] = [metrics(res, m.y0, a.u_min, a.u_max, cfg.T)]
    table(title, rows)


def main() -> None:
    t0 = time.perf_counter()

    # --- 1. physical simulator, identified design ------------------------------------------
    # The paper's settings of the identified model (the shipped config is the tuned design).
    cfg = paper_design(load_config("configs/dq250_identified.toml"))
    g = cfg.gpc
    d_ca = mean_command_age(cfg)
    sim = Simulator(PlantModel(cfg.plant), cfg.T)
    base = make_controllers(cfg)
    ctrl = {"pi": base["pi"], "smith": base["smith"],
            "gpc_average": base["gpc_average"], "gpc_scheduled": base["gpc_scheduled"]}
    ts, lam_ts = timestamp_gpc(cfg, d_ca, g.hc, g.hp_after_delay, "gpc_ts")
    ctrl["gpc_ts"] = ts
    # Long horizons: λ by the rule over the whole table for the paper's methods.
    lam_long = rule_lambda(cfg, range(g.d_min, g.d_max + 1), g.hc, LONG_HP)
    cfg_long = dataclasses.replace(cfg, gpc=dataclasses.replace(g, hp_after_delay=LONG_HP, lam=lam_long))
    ctrl.update(paper_methods(cfg_long, "_hp78"))
    ts_long, lam_ts_long = timestamp_gpc(cfg, d_ca, g.hc, LONG_HP, "gpc_ts_hp78")
    ctrl["gpc_ts_hp78"] = ts_long
    cfg_rob = dataclasses.replace(cfg, gpc=dataclasses.replace(g, hp_after_delay=LONG_HP, lam=ROBUST_LAM))
    ctrl.update(paper_methods(cfg_rob, "_hp78_lam5"))
    ctrl["gpc_ts_hp78_lam5"] = timestamp_gpc(cfg, d_ca, g.hc, LONG_HP, "gpc_ts_hp78_lam5", ROBUST_LAM)[0]
    print(f"identified design: hc = {g.hc}; d_ca = {d_ca} (mean held command age); "
          f"λ shipped = {g.lam:g}, gpc_ts = {lam_ts:g}; hp = d + {LONG_HP}: "
          f"paper methods λ = {lam_long:g}, gpc_ts λ = {lam_ts_long:g}")
    run_case(f"PHYSICAL simulator, configs/dq250_identified.toml, {len(SEEDS)} seeds, "
             f"{STEP} m step over {DURATION} s",
             lambda: PhysicalPlant(sim, cfg.model.u0), ctrl, cfg,
             no_net=("gpc_ts", "gpc_scheduled_hp78", "gpc_ts_hp78", "gpc_ts_hp78_lam5"))

    # --- 2. ARX model (11) as the plant, the paper's design --------------------------------
    cfg = load_config("configs/dq250.toml")
    g, m = cfg.gpc, cfg.model
    d_ca = mean_command_age(cfg)
    base = make_controllers(cfg)
    ctrl = {"pi": base["pi"], "smith": base["smith"],
            "gpc_average": base["gpc_average"], "gpc_scheduled": base["gpc_scheduled"]}
    ts, lam_ts = timestamp_gpc(cfg, d_ca, g.hc, g.hp_after_delay, "gpc_ts")
    ctrl["gpc_ts"] = ts
    print(f"\npaper design: hc = {g.hc}, hp = d + {g.hp_after_delay}; d_ca = {d_ca}; "
          f"λ shipped = {g.lam:g}, gpc_ts = {lam_ts:g}")
    run_case(f"ARX model (11) as plant, configs/dq250.toml, {len(SEEDS)} seeds, {STEP} m step over {DURATION} s",
             lambda: ArxPlant(m.A, m.B, m.u0, m.y0), ctrl, cfg, no_net=("gpc_ts",))

    print(f"\n({time.perf_counter() - t0:.1f} s)")


if __name__ == "__main__":
    main()
