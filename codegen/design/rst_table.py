"""The designed RST rows as the law and the C read them: one row per delay, zero-padded."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "RstTable",
    "r_terms",
    "round_half_up_ratio",
]


def round_half_up_ratio(num: int, den: int) -> int:
    """floor(num/den + 1/2) for num >= 0, den > 0, in integers (halves round up)."""
    return (2 * num + den) // (2 * den)


def r_terms(rows) -> tuple[int, ...]:
    """Per row, how many of R[1], R[2], ... the step multiplies: up to the row's last nonzero one.

    ``rows`` holds each row's R[1..n_du] (R[0] = 1 left out) as the C stores
    them: rounded to its real type, or quantised to counts. The zeros after a
    row's last nonzero coefficient (the padding of a short row, d + 1 nonzero
    in row d) are not read by the step; the C and every twin stop there
    (docs/controller-step.md).

    Examples
    --------
    >>> r_terms([(0.5, 0.0, 0.0), (0.5, 0.0, 0.25), (0.0, 0.0, 0.0)])
    (1, 3, 0)
    """
    out = []
    for row in rows:
        n = len(row)
        while n and row[n - 1] == 0:
            n -= 1
        out.append(n)
    return tuple(out)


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
