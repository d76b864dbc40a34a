"""The model stage: the valve-clutch plant (eqs 1-9), its simulator, PRBS and least-squares ARX identification."""
