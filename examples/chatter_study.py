"""The valve inside its chatter band, and the small negative P_R of the linearised orifice.

Run: python examples/chatter_study.py [CONFIG]
"""

import sys

import numpy as np

from codegen.base.config import load_config
from codegen.model.plant import PlantModel
from codegen.model.simulator import Simulator

cfg = load_config(sys.argv[1] if len(sys.argv) > 1 else "configs/dq250.toml")
plant = PlantModel(cfg.plant)
sim = Simulator(plant, cfg.T)
band = plant.operating_range().chatter_u
u_mid = sum(band) / 2
res = sim.run(np.r_[np.full(50, band[0] - 0.005), np.full(450, u_mid)])
tail = slice(300, None)  # the last 200 ms, after the transient
switches = np.count_nonzero(np.diff(res.phase[tail].astype(int)))
dx = (res.x[tail] - cfg.plant.alpha) * 1e6
print(f"chatter band u = ({band[0]:.4f}, {band[1]:.4f}) V; at u = {u_mid:.4f} V over the last 200 ms: "
      f"{switches} phase switches ({switches / 200:.2f} per ms), x - alpha in [{dx.min():.2f}, {dx.max():.2f}] um, "
      f"P_R in [{res.P_R[tail].min() / 1e3:.1f}, {res.P_R[tail].max() / 1e3:.1f}] kPa")
step = sim.run(np.r_[np.full(10, 0.0), np.full(300, 0.02)])
print(f"0 -> 0.02 V step from rest: min P_R = {step.P_R.min() / 1e3:.1f} kPa (linearised orifice; P_T = {cfg.plant.P_T:g} Pa)")
