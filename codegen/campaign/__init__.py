"""Closed-loop campaigns on the physical plant: validation scenarios, plant spread, requirements, actuator limits."""
