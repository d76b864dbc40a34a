"""Step response of the paper's design on its own ARX model as λ varies (d = 0; with hi = d + 1,
hp = d + hc and no reference filter the response for any d is this one shifted by d samples).

Run: python examples/lambda_study.py [CONFIG]
"""

import sys

import numpy as np

from codegen.base.config import load_config
from codegen.design.gpc import DesignError, closed_loop_arx, design_delay

cfg = load_config(sys.argv[1] if len(sys.argv) > 1 else "configs/dq250.toml")
A, B, g = cfg.model.A, cfg.model.B, cfg.gpc
print("| λ | overshoot | rise 10–90 % [samples] | spectral radius |")
print("| --- | --- | --- | --- |")
for lam in (1e-6, 2e-6, 5e-6, 1e-5, 5e-5, 8e-5, 9e-5, 9.1e-5, 1e-4, 2e-4, 1e-3):
    try:
        row = design_delay(A, B, 0, g.hc, g.hi_after_delay, g.hp_after_delay, lam, T_s=cfg.T)
    except DesignError:
        print(f"| {lam:g} | unstable | | |")
        continue
    y, _ = closed_loop_arx(A, B, 0, row, 1.0, 3000)
    rise = int(np.argmax(y >= 0.9) - np.argmax(y >= 0.1))
    print(f"| {lam:g} | {max(y.max() - 1.0, 0.0) * 100:.2f} % | {rise} | {row.spectral_radius:.3f} |")
