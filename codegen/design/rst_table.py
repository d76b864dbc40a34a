"""The designed RST rows as the law and the C read them: one row per delay, zero-padded."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "RstTable",
    "round_half_up_ratio",
]


def round_half_up_ratio(num: int, den: int) -> int:
    """floor(num/den + 1/2) for num >= 0, den > 0, in integers (halves round up)."""
    return (2 * num + den) // (2 * den)


@dataclass(frozen=True)
class RstTable:
    """Rows of incremental RST coefficients, one per delay, zero-padded to common lengths.

    Row r implements R(q⁻¹) Δu(k) = T·r(k) − S(q⁻¹) y(k) for delay ``d[r]``;
    ``R[:, 0]`` is 1.
    """

    d: tuple[int, ...]
    R: tuple[tuple[float, ...], ...]
    S: tuple[tuple[float, ...], ...]
    T: tuple[float, ...]

    @classmethod
    def from_rows(cls, rows) -> "RstTable":
        """Build from objects with ``d``, ``R``, ``S``, ``T`` (e.g. DelayDesign)."""
        n_r = max(len(r.R) for r in rows)
        n_s = max(len(r.S) for r in rows)
        return cls(
            d=tuple(int(r.d) for r in rows),
            R=tuple(tuple(float(v) for v in r.R) + (0.0,) * (n_r - len(r.R)) for r in rows),
            S=tuple(tuple(float(v) for v in r.S) + (0.0,) * (n_s - len(r.S)) for r in rows),
            T=tuple(float(r.T[0]) for r in rows),
        )

    @property
    def n_du(self) -> int:
        """Length of the Δu history the law reads: Δu(k-1) … Δu(k-n_du)."""
        return len(self.R[0]) - 1

    @property
    def n_y(self) -> int:
        """Length of the output history: y(k) … y(k-n_y+1)."""
        return len(self.S[0])
