"""The metric columns of a campaign row, shared by the spec, the chunks and the results."""

__all__ = ["METRICS"]

METRICS = ("rise_time_s", "overshoot_pct", "settling_time_s", "error_pct", "final_error_pct", "saturated_pct",
           "max_abs_u_V", "iae_m_s")
"""Float metrics of a row, in column order (then ``stable``)."""
