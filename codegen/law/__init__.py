"""The law stage: the controller step as the C runs it (float scalar and array forms, fixed point) and the PI and Smith baselines."""
