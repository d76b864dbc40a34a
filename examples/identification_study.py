"""How the ARX fit of the simulator depends on the model order and the PRBS bit hold.

Run: python examples/identification_study.py [CONFIG]
Prints one row per (na, nb, bit hold): validation fit, DC gain and pole moduli.
"""

import dataclasses
import sys

import numpy as np

from codegen.base.config import load_config
from codegen.model.identification import identify_from_config
from codegen.model.plant import PlantModel

cfg = load_config(sys.argv[1] if len(sys.argv) > 1 else "configs/dq250.toml")
plant = PlantModel(cfg.plant)
u0, du = cfg.identification.u0, cfg.identification.amplitude
slope = (plant.equilibrium(u0 + du)[7] - plant.equilibrium(u0 - du)[7]) / (2 * du)
print(f"operating point u0 = {u0:g} V; slope of the equilibrium x_p(u) there: {slope:.4g} m/V\n")
print("| ARX (na, nb, nk) | bit hold [samples] | fit on validation | DC gain [m/V] | pole moduli |")
print("| --- | --- | --- | --- | --- |")
for na in (2, 3):
    for hold in (3, 10, 50, 100):
        ident = dataclasses.replace(cfg.identification, na=na, nb=na, bit_hold=hold, prbs_bits=9)
        res = identify_from_config(dataclasses.replace(cfg, identification=ident))
        poles = ", ".join(f"{p:.4f}" for p in np.abs(res.model.poles()))
        print(f"| ({na}, {na}, 1) | {hold} | {res.fit_validation:.1f} % | {res.model.dc_gain:.4g} | {poles} |")
