"""The design stage: the GPC per delay (Diophantine, T-filter, gamma, RST, poles, margins), the lambda rule, the delay methods, fixed-point formats, design.json."""
