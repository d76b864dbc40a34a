"""Table coverage of the vectors a verification ran: every row selected, every nonzero coefficient observable.

*Observable*: a one-ulp change of the coefficient (in the C's real type, away
from zero) changes at least one compared bit somewhere in the vectors run.
The coefficients counted are those the step multiplies and that are nonzero;
the zero padding after a row's last nonzero R is not read by the step at all
(:func:`codegen.design.rst_table.r_terms`), so no vector can observe it: it
is counted apart (``TableCoverage.not_read``), and the A2L marks it read-only.
Until the first sample where the changed C's voltage differs, its whole state
equals the unchanged one bit for bit (the coefficients act only through u,
and y, r, τ and the row do not depend on them). So a coefficient of row ρ is
observable exactly when, at some sample k that used row ρ, the step evaluated
on the recorded state before k with that coefficient nudged gives a u whose
bits differ from the recorded u. That is evaluated here for every sample and
every coefficient at once with numpy, in the C's real type and the C's order
of operations (elementwise IEEE operations, no reductions), from the twin's
recorded states — exact, not an estimate.

:func:`directed_vectors` generates open-loop vectors that the closed-loop
scenarios do not provide: a delay pattern that drives the estimate to every
row of the table, then inputs around the operating point with magnitudes over
many decades (so each term of the sum dominates at some sample and its last
bit shows), saturation both ways, missing frames, non-finite inputs, and τ
beyond the table or the buffer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from codegen.law.gpc import GpcController
from codegen.design.rst_table import RstTable, r_terms, round_half_up_ratio

__all__ = ["Recorded", "TableCoverage", "record_open_loop", "table_coverage", "directed_vectors", "tau_pattern",
           "search_vectors", "status_coverage"]


@dataclass(frozen=True)
class Recorded:
    """One run's outputs and the twin's instance state before and after every step (C struct layout)."""

    name: str
    outputs: np.ndarray   # fields u, delay, row, status
    states: np.ndarray    # after each step
    init_state: np.ndarray  # before the first step (shape (1,))


@dataclass(frozen=True)
class TableCoverage:
    """Rows selected and coefficients observed over a set of runs."""

    rows_total: int
    rows_selected: tuple[int, ...]
    coefficients_total: int
    unobserved: tuple[str, ...]   # "row 3 (d = 3) S[1]" ...
    unselected: tuple[str, ...]   # "row 11 (d = 11)" ...
    not_read: int = 0             # padding slots after each row's last nonzero R: the step never reads them

    @property
    def rows_pct(self) -> float:
        return 100.0 * len(self.rows_selected) / self.rows_total if self.rows_total else 100.0

    @property
    def coefficients_pct(self) -> float:
        n = self.coefficients_total
        return 100.0 * (n - len(self.unobserved)) / n if n else 100.0

    @property
    def complete(self) -> bool:
        return not self.unobserved and not self.unselected


def record_open_loop(b, twin: GpcController, inputs, u0: float, y0: float, name: str):
    """Step the C and the twin on ``inputs`` (y, tau, new, r); (first :class:`verify.binding.twin.Mismatch` or None, Recorded).

    The twin's outputs and state are recorded after every step, in the C
    struct's layout, as long as the two agree bit for bit.
    """
    from verify.binding.numeric import codec_of
    from verify.binding.twin import compare_after_step

    codec = codec_of(twin)
    sig = codec.signal
    as_c = (lambda v: v) if codec.fixed else float
    b.reset(codec.u_arg(u0), codec.y_arg(y0))
    twin.reset(codec.u_arg(u0), codec.y_arg(y0))
    sdt, odt = b.state.numpy_dtype(), b.outputs.numpy_dtype()
    init = np.frombuffer(b.twin_state_bytes(twin), dtype=sdt).copy()
    states, outs = [], []
    mismatch = None
    x, step, inst, out = b.x, b.step_fn, b.inst, b.out
    with np.errstate(over="ignore", invalid="ignore"):
        for k, (y, tau, new, r) in enumerate(inputs):
            yv, rv = sig(y), sig(r)
            x.y, x.tau, x.new_measurement, x.r = as_c(yv), int(tau), bool(new), as_c(rv)
            step(inst, x, out)
            ut = twin.step(yv, int(tau), bool(new), rv)
            tb, ob = b.twin_state_bytes(twin), b.twin_out_bytes(twin, ut)
            if b.out_buf[:] != ob or b.inst_buf[:] != tb:
                mismatch = compare_after_step(b, twin, ut, k, (yv, tau, new, rv))
                if mismatch is not None:
                    break
            states.append(tb)
            outs.append(ob)
    st = np.frombuffer(b"".join(states), dtype=sdt) if states else np.zeros(0, dtype=sdt)
    ou = np.frombuffer(b"".join(outs), dtype=odt) if outs else np.zeros(0, dtype=odt)
    return mismatch, Recorded(name, ou, st, init)


def _coefficients(table: RstTable, real) -> list[tuple[int, str, int, np.ndarray]]:
    """(row, family, index, the row's [T, S..., R[1..]] with that coefficient nudged) for every nonzero one."""
    out = []
    for r in range(len(table.d)):
        base = np.array([table.T[r], *table.S[r], *table.R[r][1:]], dtype=np.float64).astype(real)
        names = ["T"] + [f"S[{i}]" for i in range(len(table.S[r]))] + \
                [f"R[{i}]" for i in range(1, len(table.R[r]))]
        for j, (c, nm) in enumerate(zip(base, names)):
            if c == 0:
                continue
            nudged = base.copy()
            nudged[j] = np.nextafter(c, real(np.inf) if c > 0 else real(-np.inf))
            fam, _, idx = nm.partition("[")
            out.append((r, fam, int(idx.rstrip("]")) if idx else 0, nudged))
    return out


def _u_of(coef: np.ndarray, r: np.ndarray, yh: np.ndarray, duh: np.ndarray, u_prev: np.ndarray,
          u_min, u_max, n_y: int, n_du: int) -> np.ndarray:
    """The step's u for arrays of samples, the C's operation order (acc = T r − Σ S y − Σ R Δu, clamp).

    ``n_du`` is the row's R terms (the C stops at its last nonzero R)."""
    acc = coef[0] * r
    for i in range(n_y):
        acc = acc - coef[1 + i] * yh[:, i]
    for i in range(n_du):
        acc = acc - coef[1 + n_y + i] * duh[:, i]
    u = u_prev + acc
    return np.where(u > u_max, u_max, np.where(u >= u_min, u, u_min))


def _fixed_coefficients(qt) -> list[tuple[int, str, int, np.ndarray]]:
    """As :func:`_coefficients` for a quantised table: each nonzero count nudged by one count away from 0."""
    out = []
    for r in range(len(qt.d)):
        base = np.array([qt.T[r], *qt.S[r], *qt.R[r]], dtype=object)
        names = ["T"] + [f"S[{i}]" for i in range(len(qt.S[r]))] + [f"R[{i}]" for i in range(1, len(qt.R[r]) + 1)]
        for j, (c, nm) in enumerate(zip(base, names)):
            if c == 0:
                continue
            nudged = base.copy()
            nudged[j] = c + (1 if c > 0 else -1)
            fam, _, idx = nm.partition("[")
            out.append((r, fam, int(idx.rstrip("]")) if idx else 0, nudged))
    return out


def _u_of_fixed(coef, r, yh, duh, u_prev, u_min: int, u_max: int, n_y: int, n_du: int, fmt) -> np.ndarray:
    """The fixed-point step's u for arrays of samples (exact integers, the C's rescale)."""
    from codegen.design.fixed_formats import rescale

    acc = coef[0] * r
    for i in range(n_y):
        acc = acc - coef[1 + i] * yh[:, i]
    for i in range(n_du):
        acc = acc - coef[1 + n_y + i] * duh[:, i]
    u = u_prev + np.array([rescale(int(a), fmt.shift, fmt.rounding) for a in acc], dtype=object)
    return np.where(u > u_max, u_max, np.where(u >= u_min, u, u_min))


def table_coverage(table: RstTable, numeric_type: str, u_min: float, u_max: float,
                   runs: list[Recorded], fixed=None) -> TableCoverage:
    """Rows selected and coefficients observable (module docstring) over ``runs``.

    ``fixed``, the :class:`codegen.design.fixed_formats.FixedDesign` of a fixed-point variant: the
    coefficients are nudged by one count and the law recomputed in exact
    integers (``u_min``, ``u_max`` are then ignored: the table's counts).
    """
    if fixed is not None:
        qt = fixed.table
        real = object
        lo, hi = qt.u_min, qt.u_max
    else:
        real = np.float32 if numeric_type == "float32" else np.float64
        bits = np.uint32 if numeric_type == "float32" else np.uint64
        lo, hi = real(u_min), real(u_max)
    n_y, n_du = table.n_y, table.n_du
    per_row: dict[int, list[tuple]] = {}
    for run in runs:
        if run.outputs.size == 0:
            continue
        before = np.concatenate([run.init_state, run.states[:-1]])
        rows = run.outputs["row"].astype(np.int64)
        for r in np.unique(rows).tolist():
            m = rows == r
            per_row.setdefault(r, []).append((
                run.states["r_prev"][m].astype(real), run.states["yh"][m].astype(real).reshape(-1, n_y),
                before["duh"][m].astype(real).reshape(-1, n_du), before["u_prev"][m].astype(real),
                run.outputs["u"][m].astype(real)))
    merged = {r: tuple(np.concatenate(parts) for parts in zip(*chunks)) for r, chunks in per_row.items()}
    coeffs = _coefficients(table, real) if fixed is None else _fixed_coefficients(fixed.table)
    # The R terms of each row as the C multiplies them: up to the last nonzero R of its stored values.
    if fixed is None:
        n_r = r_terms([np.array(row[1:], dtype=np.float64).astype(real) for row in table.R])
    else:
        n_r = r_terms(fixed.table.R)
    unobserved = []
    with np.errstate(over="ignore", invalid="ignore"):
        for r, fam, idx, nudged in coeffs:
            data = merged.get(r)
            seen = False
            if data is not None:
                rr, yh, duh, up, u = data
                if fixed is not None:
                    got = _u_of_fixed(nudged, rr, yh, duh, up, lo, hi, n_y, n_r[r], fixed.formats)
                    seen = bool(np.any(got != u))
                else:
                    got = _u_of(nudged, rr, yh, duh, up, lo, hi, n_y, n_r[r])
                    seen = bool(np.any(got.view(bits) != u.view(bits)))
            if not seen:
                unobserved.append(f"row {r} (d = {table.d[r]}) {fam}" + (f"[{idx}]" if fam != "T" else ""))
    selected = tuple(sorted(merged))
    unselected = tuple(f"row {r} (d = {table.d[r]})" for r in range(len(table.d)) if r not in merged)
    return TableCoverage(rows_total=len(table.d), rows_selected=selected, coefficients_total=len(coeffs),
                         unobserved=tuple(unobserved), unselected=unselected,
                         not_read=sum(n_du - n for n in n_r))


# --- directed vectors --------------------------------------------------------------------

def tau_pattern(d: int, n: int) -> list[int]:
    """N values of τ whose window estimate round_half_up(2·Σ/N) is d (exact; checked)."""
    total = (n * d) // 2
    base, extra = divmod(total, n)
    pattern = [base + 1] * extra + [base] * (n - extra)
    if round_half_up_ratio(2 * sum(pattern), n) != d:
        raise ValueError(f"no τ pattern of {n} values gives the estimate {d}")
    return pattern


def _row_prefix(twin: GpcController, r: int) -> list[int]:
    """The τ of N frames that put the window estimate on row r (all zeros when not scheduled)."""
    n = twin.window.n
    return tau_pattern(twin.d[r], n) if twin.scheduled else [0] * n


def directed_vectors(twin: GpcController, u0: float, y0: float, y_scale: float, seed: int = 12345,
                     per_row: int = 400) -> list[tuple[str, float, float, list[tuple]]]:
    """Open-loop vectors (name, u0, y0, [(y, tau, new, r), ...]) for what the closed loops miss (module docstring).

    ``y_scale`` is the size of a typical output change (e.g. the step of the
    scenarios); each vector starts from reset(u0, y0) of its own.
    """
    rng = np.random.default_rng(seed)
    out = []
    rows = range(len(twin.d)) if twin.scheduled else [0]
    n = twin.window.n
    for r in rows:
        pattern = _row_prefix(twin, r)
        seq = [(y0, pattern[k], True, y0) for k in range(n)]
        # Magnitudes over many decades around the operating point, both signs.
        mags = y_scale * 10.0 ** rng.uniform(-6.0, 1.0, per_row)
        ys = y0 + mags * rng.choice([-1.0, 1.0], per_row)
        rs = y0 + y_scale * 10.0 ** rng.uniform(-6.0, 0.5, per_row) * rng.choice([-1.0, 1.0], per_row)
        seq += [(float(ys[k]), pattern[k % n], True, float(rs[k])) for k in range(per_row)]
        out.append((f"row_{twin.d[r]}", u0, y0, seq))
    # Term probes per row: from u at the admissible value nearest 0 (u = acc exactly, every bit of
    # the sum shows) and y = r = 0 (no S·y terms), an impulse in r makes T·r the whole sum, and the
    # increment it leaves makes R[1], R[2], … dominate the samples after it; an impulse in y does
    # the same for S[0] and the S terms it shifts through.
    fmt = getattr(twin, "fmt", None)  # fixed point: the twin holds counts; the vectors are real values
    lu, ls = (fmt.u.lsb, fmt.s.lsb) if fmt is not None else (1.0, 1.0)
    lo, hi = twin.u_min * lu, twin.u_max * lu
    u_zero = float(min(max(0.0, float(lo)), float(hi)))
    room = 0.2 * float(hi - lo)
    up = 1.0 if u_zero - float(lo) <= float(hi) - u_zero else -1.0  # move into the range
    for r in rows:
        pattern = _row_prefix(twin, r)
        t_r, s0 = float(twin.T[r]) * ls, float(twin.S[r][0]) * ls
        zeros = [(0.0, pattern[k % n], True, 0.0) for k in range(n + twin.n_du + twin.n_y + 2)]
        if t_r != 0.0:
            seq = zeros[:n] + [(0.0, pattern[n % n], True, up * room / t_r)] + zeros[n + 1:]
            out.append((f"probe_T_R_row_{twin.d[r]}", u_zero, 0.0, seq))
        if s0 != 0.0:
            seq = zeros[:n] + [(-up * room / s0, pattern[n % n], True, 0.0)] + zeros[n + 1:]
            out.append((f"probe_S_row_{twin.d[r]}", u_zero, 0.0, seq))
    # Statuses and clamps: saturation both ways, missing frames, non-finite inputs, τ outside the table.
    seq = []
    big = y_scale * 1e3
    d_top = twin.window.d_max
    for k in range(3 * n):
        seq.append((y0 + (big if (k // n) % 2 == 0 else -big), k % 3, k % 4 != 0, y0))
    for v in (float("nan"), float("inf"), -float("inf")):
        seq.append((v, 1, True, y0))
        seq.append((y0, 1, True, v))
    seq += [(y0, 2 * d_top + 3, True, y0)] * (2 * n)   # beyond the table: clamped high (and past a buffer)
    seq += [(y0, 0, True, y0)] * (2 * n)               # the smallest delay: clamped low when d_min > 0
    seq += [(y0, 1, False, y0)] * n                    # nothing new
    # Finite values of opposite signs near the type's maximum, with gaps between them: the buffered
    # receiver's interpolation overflows there and must hold (the state stays finite).
    if fmt is not None:  # beyond the word: the sensor saturates, the law rejects it as out of range
        top = 4.0 * fmt.y.lsb * (1 << (fmt.word - 1))
    else:
        top = float(np.finfo(np.float32 if twin.dtype is np.float32 else np.float64).max) * 0.9
    for k in range(4 * n):
        seq.append(((-top if (k // 3) % 2 == 0 else top), 0, k % 3 == 0, y0))
    out.append(("statuses", u0, y0, seq))
    if fmt is not None:
        out += _tie_vectors(twin, fmt, u_zero, n)
    # Resets the C must not take as given: a non-finite u0, then y0 (the operating point is used),
    # and u0 beyond either limit (clamped); the first step reports RESET_FALLBACK.
    for name, ru0, ry0 in (("reset_nan_u0", float("nan"), y0), ("reset_inf_y0", u0, float("inf")),
                           ("reset_above_u_max", float(hi) + max(1.0, abs(float(hi))), y0),
                           ("reset_below_u_min", float(lo) - max(1.0, abs(float(lo))), y0)):
        out.append((name, ru0, ry0, [(y0, 1, True, y0)] * 3))
    return out


def _tie_vectors(twin, fmt, u_start: float, n: int) -> list[tuple[str, float, float, list[tuple]]]:
    """Fixed point, nearest-even: steps whose sum is an exact tie of the rescale, with q even and odd.

    From rest at y = r = 0 the first sum is T_q·r_q alone; with T_q = 2^a·t (t odd) and
    r_q = k·2^(SHIFT−1−a), k odd, it is t·k·2^(SHIFT−1): a tie, with q = (t·k − 1)/2, whose
    parity k = 1 and k = 3 split. Random signals reach a tie once in 2^SHIFT samples.
    """
    if fmt.rounding != "nearest-even" or fmt.shift == 0:
        return []
    t_q = int(twin.T[0])
    if t_q == 0:
        return []
    a = (t_q & -t_q).bit_length() - 1
    if fmt.shift - 1 - a < 0:
        return []
    pattern = _row_prefix(twin, 0)
    out = []
    for k in (1, 3, -1, -3):
        r_q = k << (fmt.shift - 1 - a)
        if not fmt.r_min <= r_q <= fmt.r_max:
            continue
        seq = [(0.0, pattern[i], True, 0.0) for i in range(n)]
        seq.append((0.0, pattern[0], True, r_q * fmt.y.lsb))
        out.append((f"rescale_tie_{k:+d}", u_start, 0.0, seq))
    return out


def search_vectors(twin: GpcController, table: RstTable, numeric_type: str, u_min: float, u_max: float,
                   y0: float, y_scale: float, runs: list[Recorded], record, *, seed: int = 2024,
                   budget: int = 1500, length: int = 60,
                   fixed=None) -> list[tuple[str, float, float, list[tuple], Recorded]]:
    """Coverage-guided vectors: random segments kept when they observe a coefficient nothing else has.

    Each candidate aims at one unobserved coefficient of row ρ: it resets to
    a chosen state — u anywhere in the actuator range, log-uniformly close to
    a limit as often as in the middle (where the ulp of u is small, a small
    change shows), a reference level y_ref: the operating point, 0 (no S·y
    terms at all) or decades of ``y_scale`` — puts the window on row ρ, holds y = r = y_ref
    (large S·y and T·r terms that cancel, so their last bits show in a small
    sum) and kicks y or r by random amounts every few samples (large
    increments in the Δu history for the R terms). ``record(name, u0, y0,
    seq)`` runs one vector on the C and the twin and returns its
    :class:`Recorded`; the kept vectors come back with theirs. Deterministic for a seed; stops when every
    coefficient is observed or after ``budget`` candidates.
    """
    rng = np.random.default_rng(seed)
    kept = []
    missing = set(table_coverage(table, numeric_type, u_min, u_max, runs, fixed).unobserved)
    # 0: all S·y terms vanish, so a kick in r makes T·r the whole sum.
    levels = [y0, 0.0] + [s * y_scale * 10.0 ** e for e in range(-2, 4) for s in (1.0, -1.0)]
    span = u_max - u_min
    for i in range(budget):
        if not missing:
            break
        target = sorted(missing)[rng.integers(len(missing))]
        r = int(target.split()[1])
        pattern = _row_prefix(twin, r)
        n = len(pattern)
        y_ref = float(levels[rng.integers(len(levels))])
        frac = 10.0 ** rng.uniform(-6.0, 0.0)
        u_start = float(u_min + span * (frac if rng.random() < 0.5 else 1.0 - frac))
        seq = [(y_ref, pattern[k], True, y_ref) for k in range(n)]
        every = int(rng.integers(1, 6))
        for k in range(length):
            y, rr = y_ref, y_ref
            if k % every == 0:
                kick = y_scale * 10.0 ** rng.uniform(-8.0, 1.0) * rng.choice([-1.0, 1.0])
                if rng.random() < 0.5:
                    y = y_ref + kick
                else:
                    rr = y_ref + kick
            seq.append((y, pattern[k % n], True, rr))
        rec = record(f"search_{i}", u_start, y_ref, seq)
        own = table_coverage(table, numeric_type, u_min, u_max, [rec], fixed)
        gained = missing - set(own.unobserved)
        if gained:
            missing -= gained
            kept.append((f"search_{i}", u_start, y_ref, seq, rec))
    return kept


# --- status and path coverage ----------------------------------------------------------------

def status_coverage(runs: list[Recorded], *, scheduled: bool, buffered: bool, u_min: float, u_max: float,
                    numeric_type: str, window: int, fixed=None) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(paths seen, paths missed): every status bit set and clear, both clamps, the window's or buffer's paths."""
    from codegen.law.gpc import (STATUS_BUFFER_GAP, STATUS_DELAY_CLAMPED, STATUS_MEASUREMENT_MISSING,
                                     STATUS_NONFINITE_INPUT, STATUS_SATURATED)

    real = {"float32": np.float32, "float64": np.float64}.get(numeric_type, np.int64)
    bits = {"SATURATED": STATUS_SATURATED, "MEASUREMENT_MISSING": STATUS_MEASUREMENT_MISSING,
            "NONFINITE_INPUT": STATUS_NONFINITE_INPUT}
    if scheduled:
        bits["DELAY_CLAMPED"] = STATUS_DELAY_CLAMPED
    if buffered:
        bits["BUFFER_GAP"] = STATUS_BUFFER_GAP
    want = [f"{b} {state}" for b in bits for state in ("set", "clear")]
    want += ["u clamped at u_max", "u clamped at u_min", "first frame after reset"]
    want += ["buffer ring wraps"] if buffered else ["window full", "window ring wraps"]
    seen = set()
    hi, lo = (real(u_max), real(u_min)) if fixed is None else (fixed.table.u_max, fixed.table.u_min)
    for run in runs:
        if run.outputs.size == 0:
            continue
        st = run.outputs["status"]
        for b, mask in bits.items():
            if np.any(st & mask):
                seen.add(f"{b} set")
            if np.any((st & mask) == 0):
                seen.add(f"{b} clear")
        sat = (st & STATUS_SATURATED) != 0
        u = run.outputs["u"].astype(real)
        if np.any(sat & (u == hi)):
            seen.add("u clamped at u_max")
        if np.any(sat & (u == lo)):
            seen.add("u clamped at u_min")
        both = np.concatenate([run.init_state, run.states])
        if np.any(~both["seen"][:-1] & both["seen"][1:]):
            seen.add("first frame after reset")
        if buffered:
            pos = both["yb_pos"].astype(np.int64)
            if np.any((pos[:-1] == 0) & (pos[1:] > 0)):
                seen.add("buffer ring wraps")
        else:
            if np.any(both["tau_count"] == window):
                seen.add("window full")
            pos = both["tau_pos"].astype(np.int64)
            if np.any((pos[:-1] == window - 1) & (pos[1:] == 0)) or (window == 1 and np.any(both["tau_count"])):
                seen.add("window ring wraps")
    return tuple(w for w in want if w in seen), tuple(w for w in want if w not in seen)
