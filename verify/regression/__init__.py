"""Regression against the design: per-step and closed-loop bounds, golden vectors, the image check of a linked or flashed table."""
