"""Sweep hc, hp and lambda of the identified design on the physical simulator with the network's delays.

Run: python examples/identified_gpc_sweep.py
One line per (hc, hp - d, lambda): IAE of a 1 cm step over 0.4 s (mean of two network seeds),
the worst overshoot as a fraction of the step (negative: never reached) and the worst share of
samples at a voltage limit. Designs are not stability-checked here: the loop shows it.
"""
import numpy as np, dataclasses, itertools
from codegen.study.closedloop import paper_design
from codegen.base.config import load_config
from codegen.study.closedloop import *
from codegen.network.links import realise
from codegen.design.methods import design_method
from codegen.law.gpc import GpcController
from codegen.model.simulator import Simulator
from codegen.model.plant import PlantModel
# The paper's settings of the identified model (the shipped config is the tuned design).
cfg0=paper_design(load_config('configs/dq250_identified.toml'))
sim=Simulator(PlantModel(cfg0.plant),cfg0.T)
n=400; y0=cfg0.model.y0; u0=cfg0.model.u0
r=np.full(n,y0+0.01); r[:10]=y0
nets=[realise(cfg0.network,n,seed=s) for s in (3,4)]
for hc, hp, lam in itertools.product((1, 2, 4), (4, 10, 20, 40, 78), (0.01, 0.1, 1, 10, 100)):
    if hp<hc: continue
    cfg=dataclasses.replace(cfg0,gpc=dataclasses.replace(cfg0.gpc,lam=lam,hc=hc,hp_after_delay=hp))
    try: md=design_method(cfg,'gain_scheduled',analyse=False)
    except Exception as e: continue
    c=GpcController(md.table,u_min=cfg.actuator.u_min,u_max=cfg.actuator.u_max,scheduled=True)
    iae=[];os=[];sat=[]
    for net in nets:
        res=run_closed_loop(PhysicalPlant(sim,u0),c,net,r,u0,y0)
        iae.append(np.abs(res.y-r)[10:].sum()*1e-3); os.append((res.y.max()-y0)/0.01-1); sat.append(np.mean((res.u<=cfg.actuator.u_min+1e-9)|(res.u>=cfg.actuator.u_max-1e-9)))
    print(hc,hp,lam,f'iae={np.mean(iae):.2e} os={np.max(os):.3f} sat={np.max(sat):.2f}',flush=True)
