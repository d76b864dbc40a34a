"""The verify report: a short table for the terminal, and verify_report.md / verify_report.json."""

from __future__ import annotations

import json
import math
from pathlib import Path

from verify.regression.bounds import PerStep
from verify.regression.closed_loop import ClosedLoop
from verify.suite import ScenarioResult, VariantResult, VerifyReport

__all__ = ["summary_table", "report_markdown", "report_json", "report_files"]

_NT = {"float32": "f32", "float64": "f64", "fixed": "fixed"}


def _g(x: float | None, digits: int = 2) -> str:
    if x is None:
        return "-"
    if isinstance(x, float) and math.isnan(x):
        return "nan"
    return f"{x:.{digits}e}" if x != 0 else "0"


def _dev(p: PerStep | None) -> str:
    if p is None:
        return "-"
    return f"{_g(p.worst_abs)} (≤ {_g(p.bound_at_worst if p.worst_abs else p.max_bound)})"


def _variant_name(v: VariantResult) -> str:
    x = v.variant
    return f"{x.prefix} ({x.method}, {_NT[x.numeric_type]})"


def _verdict(rep: VerifyReport) -> str:
    """PASS or FAIL, and what a PASS did not check: the target-only branches no target of the run compiled."""
    if not rep.ok:
        return "FAIL"
    gaps = [u for v in rep.variants for u in v.unexercised]
    return "PASS, except: " + "; ".join(gaps) if gaps else "PASS"


def _rows(rep: VerifyReport):
    for v in rep.variants:
        if v.problems:
            yield v, None
        for s in v.scenarios:
            yield v, s


def summary_table(rep: VerifyReport) -> str:
    """The terminal table: scenario, samples, bit-exact, worst design deviation, saturation count, host/ARM."""
    out = _scenario_table(rep)
    for v in rep.variants:
        out += _variant_lines(rep, v)
    if rep.assurance is not None:
        out += _assurance_lines(rep.assurance)
    out.append(rep.arm)
    out.append(_verdict(rep) + f": {sum(len(v.scenarios) for v in rep.variants)} scenario runs, "
               f"{sum(s.ran for v in rep.variants for s in v.scenarios)} samples, {rep.seconds:.1f} s")
    return "\n".join(out) + "\n"


def _scenario_table(rep: VerifyReport) -> list[str]:
    """The table's lines: one per scenario run (or interface failure), columns padded to their widest cell."""
    head = ("variant", "scenario", "samples", "bit-exact", "worst |Δu| vs design (bound)", "saturated", "checked on")
    lines = []
    for v, s in _rows(rep):
        if s is None:
            lines.append((_variant_name(v), "interface", "-", "NO", "(see INTERFACE below)", "-", "-"))
            continue
        be = "yes" if s.bit_exact else f"NO (k={s.mismatch.sample})" if s.mismatch else "NO"
        where = s.checked_on if s.arm_ok is not False else "host; ARM FAILED"
        lines.append((_variant_name(v), s.scenario, str(s.samples), be, _dev(s.per_step), str(s.saturated), where))
    widths = [max(len(h), *(len(r[i]) for r in lines)) if lines else len(h) for i, h in enumerate(head)]
    fmt = "  ".join(f"{{:<{w}}}" if i != 2 else f"{{:>{w}}}" for i, w in enumerate(widths))
    out = [fmt.format(*head), fmt.format(*("-" * w for w in widths))]
    out += [fmt.format(*r) for r in lines]
    return out


def _variant_lines(rep: VerifyReport, v: VariantResult) -> list[str]:
    """The lines under the table for one variant: fault, interface, golden, coverage, then the other checks."""
    out = []
    name = _variant_name(v)
    if v.fault is not None:
        out.append(f"FAULT   {name}: {v.fault.message()}")
    if v.problems:
        out.append(f"INTERFACE {name}: " + "; ".join(v.problems)
                   + f" (was {rep.c_dir} built from another config? codegen build --config ... --out {rep.c_dir})")
    if v.golden is not None:
        g = v.golden
        out.append(f"golden  {name}: {g.samples} samples, " + (
            "identical" if g.ok else (g.note or f"{g.differing} differ; first: {g.first}")
            + "; if the change of behaviour is intended: codegen verify --update-golden"))
    elif v.golden_note:
        out.append(f"golden  {name}: {v.golden_note}")
    if v.golden_written:
        out.append(f"golden  {name}: wrote {v.golden_written}")
    if v.coverage is not None:
        c = v.coverage
        n_paths = len(v.paths_seen) + len(v.paths_missed)
        out.append(f"coverage {name}: rows {len(c.rows_selected)}/{c.rows_total}, coefficients "
                   f"{c.coefficients_total - len(c.unobserved)}/{c.coefficients_total} observable"
                   + (f" ({c.not_read} padding slots not read by the step)" if c.not_read else "") + ", "
                   f"paths {len(v.paths_seen)}/{n_paths}; {len(v.directed)} directed vectors"
                   + ("" if v.coverage_ok else " — UNCOVERED: " + "; ".join(
                       [*c.unselected, *(f"{u} not observable" for u in c.unobserved), *v.paths_missed])))
    for dname, _, m in v.directed:
        if m is not None:
            out.append(f"MISMATCH {name} directed {dname}: {m.message()}")
    return out + _check_lines(name, v) + _scenario_lines(name, v)


def _check_lines(name: str, v: VariantResult) -> list[str]:
    """Structural coverage, PIL, batched SIL and object-code rules of one variant, a line each."""
    out = []
    if v.structural is not None:
        st = v.structural
        mcdc = "" if st.mcdc_pct is None else f", MC/DC {st.mcdc_shown}/{st.mcdc_conditions} conditions"
        out.append(f"struct  {name}: statements {st.lines_covered}/{st.lines_total}, branches "
                   f"{st.branches_covered}/{st.branches_total}{mcdc}"
                   + ("" if v.structural_ok else " — UNCOVERED: " + "; ".join(
                       [*(f"{u.where}" for u in st.uncovered_lines),
                        *(f"{u.where} branch {u.branch}" for u in st.uncovered_branches),
                        *(str(c) for c in st.uncovered_conditions)] or [st.disagreement or "see report"])))
    if v.structural_note and (v.structural is None or v.structural_note.startswith(("failed", "skipped"))):
        out.append(f"struct  {name}: {v.structural_note}")
    if v.pil is not None:
        for t in v.pil.targets:
            res = (f"failed: {t.error}" if t.error else f"MISMATCH: {t.mismatch}" if t.mismatch else "bit-exact")
            sz = t.sizes
            extra = "" if sz is None else f", data {sz.data} B, bss {sz.bss} B"
            ins = "" if t.instructions is None else f", {t.instructions[1]:.0f} instructions per step (mean)"
            out.append(f"pil     {name} {t.target} ({t.machine}): {res}{extra}{ins}")
    if v.pil_note:
        out.append(f"pil     {name}: {v.pil_note}")
    for b in v.batch:
        res = "bit-exact" if b["bit_exact"] else f"MISMATCH: {b['mismatch']}"
        out.append(f"batch   {name} {b['scenario']}: {b['instances']} x {b['samples']} samples, {res}")
    if v.batch_note:
        out.append(f"batch   {name}: {v.batch_note}")
    for o in v.objects:
        out.append(f"objects {name} {o.target}: " + ("ok (no data/bss, undefined only "
                   f"{', '.join(o.undefined) or 'none'}, step stack {o.step_stack} B)" if o.ok
                   else "; ".join(o.violations)))
    for n in v.objects_notes:
        out.append(f"objects {name}: {n}")
    return out + _branch_lines(name, v)


def _branch_lines(name: str, v: VariantResult) -> list[str]:
    """The target-only preprocessor branches: which targets compile each, and whether this run exercised it."""
    out = []
    if v.branches is not None:
        ran = set(v.branches_ran)
        cov = {(b.line, b.file): [] for b, _ in v.branches.target_only()}
        for b, t, code, run in v.target_coverage:
            cov[(b.line, b.file)].append(f"{len(run)}/{len(code)} lines with code executed on {t}")
        for b, ts in v.branches.target_only():
            state = "exercised" if set(ts) & ran else ("NOT EXERCISED (required)" if v.branches_required
                                                        else "not exercised")
            measured = cov[(b.line, b.file)]
            out.append(f"branch  {name}: {b.label}: compiled by {', '.join(ts)}; {state}"
                       + (f" ({'; '.join(measured)})" if measured else ""))
        out += [f"UNCOVERED {name}: {g}" for g in v.target_gaps]
    if v.branches_note:
        out.append(f"branch  {name}: {v.branches_note}")
    return out


def _branches_dict(v: VariantResult) -> dict | None:
    if v.branches is None:
        return None if not v.branches_note else {"note": v.branches_note}
    ran = set(v.branches_ran)
    return {"compared_on": list(v.branches_ran), "required": v.branches_required, "note": v.branches_note,
            "target_coverage": [{"file": b.file, "line": b.line, "target": t, "lines_with_code": list(code),
                                 "lines_executed": list(run)} for b, t, code, run in v.target_coverage],
            "target_gaps": v.target_gaps,
            "not_asked": dict(v.branches.unavailable), "not_exercised": v.unexercised,
            "target_only": [{"file": b.file, "line": b.line, "directive": b.directive, "functions": list(b.functions),
                             "compiled_by": list(ts), "exercised": bool(set(ts) & ran)}
                            for b, ts in v.branches.target_only()]}


def _scenario_lines(name: str, v: VariantResult) -> list[str]:
    """The failures of each scenario: mismatch, ARM, the per-step and closed-loop regressions."""
    out = []
    for s in v.scenarios:
        if s.mismatch is not None:
            out.append(f"MISMATCH {name} {s.scenario}: {s.mismatch.message()}")
        if s.arm_ok is False:
            out.append(f"ARM     {name} {s.scenario}: {s.arm}")
        for p, what in ((s.per_step, "C"), (s.per_step_other, "other type")):
            if p is not None and not p.ok:
                out.append(f"REGRESSION {name} {s.scenario} ({what}): {p.violations} samples beyond the bound, "
                           f"first at {p.first_violation}")
        for c in s.closed_loops:
            if not c.ok:
                out.append(f"REGRESSION {name} {s.scenario}: closed loop {c.a} vs {c.b} beyond its bound "
                           f"(|Δu| {_g(c.worst_du)} > {_g(c.bound_du)} or |Δy| {_g(c.worst_dy)} > {_g(c.bound_dy)})")
    return out


def _assurance_lines(a) -> list[str]:
    """The static rules' and the proofs' lines (``a``: verify.static.assurance.AssuranceReport)."""
    out = []
    if a.skipped:
        out.append(f"static  {a.skipped}")
    for t in a.tools:
        out.append(f"static  {t.summary()}")
        out += [f"UNDOCUMENTED {t.tool}: {f.text()}" for f in t.undocumented]
        out += [f"STALE   {t.tool}: {e}" for e in t.stale]
    for p in a.proofs:
        out.append(f"proof   {p.summary()}")
        out += [f"NOT PROVED {p.prefix}: {prop}" for prop in p.not_proved()]
    out += [f"static  FAILED to run: {f}" for f in a.failures]
    return out


def _cell(c) -> str:
    return str(c).replace("|", "\\|")


def _md_table(head, rows) -> list[str]:
    out = ["| " + " | ".join(_cell(h) for h in head) + " |", "|" + "|".join(" --- " for _ in head) + "|"]
    out += ["| " + " | ".join(_cell(c) for c in r) + " |" for r in rows]
    return out


def _cl(c: ClosedLoop | None, key: str) -> str:
    if c is None:
        return "-"
    if key == "du":
        return _g(c.worst_du) + (f" ≤ {_g(c.bound_du)}" if c.bound_du is not None else "")
    if key == "dy":
        return _g(c.worst_dy) + (f" ≤ {_g(c.bound_dy)}" if c.bound_dy is not None else "")
    return f"{c.iae_ratio:.6f}"


def report_markdown(rep: VerifyReport) -> str:
    """verify_report.md: the summary, the regression figures, golden, ARM and Cortex-M4F."""
    L = _md_summary(rep)
    for v in rep.variants:
        L += _md_variant(v)
    L += _BOUNDS_NOTE
    if rep.assurance is not None:
        from verify.static.assurance import assurance_markdown

        L += assurance_markdown(rep.assurance).splitlines() + [""]
    if rep.notes:
        L += ["## Notes", ""] + [f"- {n}" for n in rep.notes] + [""]
    return "\n".join(L)


_BOUNDS_NOTE = [
    "## How the bounds are derived", "",
    "Per step: the matrix form is evaluated on the C's own history and the difference bounded by "
    "γ_{n}(u_C)·Σ|c_i x_i| (the C's dot product, n = 1 + n_y + n_du) + the coefficients' rounding "
    "(u_C|c_i| for float32, γ_{n_j+2}(2⁻⁵³)·Σ_j|γ_j||coef_ji| for the design's float64 sums) + "
    "γ_{m}(2⁻⁵³)·Σ|terms| of the matrix form + the two additions u(k−1) + Δu + the limits' rounding. "
    "Closed loop (only where the loop is linear and time-invariant): each loop's per-sample error, "
    "including the rounding of y, r and the stored increments and the plant's float64 recursion, "
    "propagated by the ℓ1 norms of A/P, S/P, B/P and RΔ/P, P = AΔR + q^(−1−d)BS. "
    "Details: `verify/regression.py`.", ""]


def _md_summary(rep: VerifyReport) -> list[str]:
    """The title, the verdict and the table of every scenario run."""
    L = [f"# codegen verify: `{rep.c_dir}` against `{rep.config}`", "",
         f"Result: **{_verdict(rep)}** (exit status {rep.exit_status}). Plant: "
         f"{'ARX design model' if rep.plant == 'arx' else 'physical valve-clutch simulator'}. "
         f"{rep.arm}.", ""]
    rows = []
    for v, s in _rows(rep):
        if s is None:
            rows.append((_variant_name(v), "interface", "-", "no", "; ".join(v.problems), "-", "-"))
            continue
        rows.append((_variant_name(v), s.scenario, s.samples,
                     "yes" if s.bit_exact else f"**no** (sample {s.mismatch.sample if s.mismatch else '?'})",
                     _dev(s.per_step), s.saturated, s.checked_on if s.arm_ok is not False else "host; **ARM failed**"))
    L += _md_table(("variant", "scenario", "samples", "bit-exact", "worst per-step |Δu| vs design (bound)",
                    "saturated", "checked on"), rows)
    L += ["", "Bit-exact: the C's outputs (u as raw bits, delay, row, status) and every field of its instance "
          "struct equal the twin's after every sample of the closed loop (plant, network with its delays and "
          "losses, C via cffi, twin alongside).", ""]
    return L


def _md_variant(v: VariantResult) -> list[str]:
    """One variant's section: provenance, faults and mismatches, regression, then each further check."""
    name = _variant_name(v)
    L = [f"## {name}", ""]
    if v.variant.provenance:
        p = v.variant.provenance
        L.append(f"Provenance: {p['tool']}, design sha256 `{p['sha256'][:16]}…`, {p['method']}, "
                 f"{p['numeric_type']}.")
    for n in v.variant.notes:
        L.append(f"Note: {n}.")
    if v.problems:
        L += ["", "Interface problems (no scenario was run):", ""] + [f"- {p}" for p in v.problems]
        L.append("")
        return L
    if v.fault is not None:
        L += ["", f"**Fault** ({v.fault.kind}, the host checks run in a child process): {v.fault.message()}."]
    mism = [s for s in v.scenarios if s.mismatch is not None]
    for s in mism:
        m = s.mismatch
        L += ["", f"**Mismatch** in {s.scenario}: {m.message()}"]
    if v.other_type:
        L += _md_regression(v)
    L.append("")
    L += _md_replays(v) + _md_coverage(v) + _md_branches(v)
    L.append("")
    return L


def _md_branches(v: VariantResult) -> list[str]:
    """The target-only branches as a table: compiled by, exercised in this run."""
    if v.branches is None:
        return ["", f"Target-only branches: {v.branches_note}."] if v.branches_note else []
    measured: dict = {}
    for b, t, code, run in v.target_coverage:
        measured.setdefault((b.file, b.line), []).append(f"{t}: {len(run)}/{len(code)}")
    rows = [(f"`{b.file}:{b.line}`", ", ".join(b.functions) or "-", f"`{b.directive}`", ", ".join(ts),
             "yes" if set(ts) & set(v.branches_ran) else "**no**", "; ".join(measured.get((b.file, b.line), [])) or "-")
            for b, ts in v.branches.target_only()]
    L = ["", f"Target-only preprocessor branches (verify/targets/branches.py; outputs compared on "
         f"{', '.join(v.branches_ran) or 'no target'}):", ""]
    L += _md_table(("branch", "defines", "directive", "compiled by", "exercised",
                    "lines with code executed on the target (PIL instruction trace)"), rows) if rows else ["none."]
    L += [f"- **uncovered**: {g}" for g in v.target_gaps]
    if v.branches_note:
        L += ["", f"Note: {v.branches_note}."]
    return L


def _md_regression(v: VariantResult) -> list[str]:
    """The regression table: per step against the design, and the closed loops."""
    L = ["", f"Regression against the design-level float64 GPC (matrix form from γ, F, H). Other real "
         f"type: {v.other_type}.", ""]
    rows = []
    for s in v.scenarios:
        if s.per_step is None:
            continue
        c3264 = s.closed_loops[0] if s.closed_loops else None
        c64d = s.closed_loops[1] if len(s.closed_loops) > 1 else None
        p32, p64 = ((s.per_step, s.per_step_other) if v.variant.numeric_type == "float32"
                    else (s.per_step_other, s.per_step))
        why = c3264.why_no_bound if c3264 and c3264.why_no_bound else "LTI bound"
        rows.append((s.scenario, _dev(p32), _dev(p64), _cl(c3264, "du"), _cl(c3264, "dy"),
                     _cl(c3264, "iae"), _cl(c64d, "du"), _cl(c64d, "dy"), why))
    L += _md_table(("scenario", "per step: C f32 vs design", "per step: C f64 vs design",
                    "closed loop f32 vs f64: |Δu| [V]", "|Δy|", "IAE f32 / IAE f64",
                    "closed loop f64 vs design: |Δu|", "|Δy|", "closed-loop bound"), rows)
    if any(s.scenario == "faults" for s in v.scenarios):
        L += ["", "In `faults` the two real types differ by design: a sensor value of 1e300 is not finite in "
              "float32 (rejected, the previous y is held) but is in float64 (accepted; the law saturates)."]
    excl = [(s.scenario, s.per_step.excluded) for s in v.scenarios if s.per_step and s.per_step.excluded]
    if excl:
        L += ["", "Samples not compared per step because the bound overflows or spans the actuator range "
              "(huge injected inputs in the history): " + ", ".join(f"{n}: {k}" for n, k in excl) + "."]
    return L


def _md_replays(v: VariantResult) -> list[str]:
    """The golden vectors, the ARM replay table and the Cortex-M4F figures."""
    L = []
    if v.golden is not None:
        g = v.golden
        L.append(f"Golden vectors `{Path(g.path).name}`: {g.samples} samples, "
                 + ("identical." if g.ok else (g.note or f"**{g.differing} differ**; first: {g.first}.")))
    elif v.golden_note:
        L.append(f"Golden vectors: {v.golden_note}.")
    arm_rows = [(s.scenario, s.arm) for s in v.scenarios]
    L += ["", "ARM (qemu-user) replay of each scenario's recorded inputs, compared with the twin:", ""]
    L += _md_table(("scenario", "result"), arm_rows)
    if v.cortex_m4:
        c = v.cortex_m4
        L += ["", f"Cortex-M4F ({c['compiler']}; `{c['flags']}`): text {c['text']} B, rodata {c['rodata']} B, "
              f"data {c['data']} B, bss {c['bss']} B; step stack {c['step_stack_bytes']} B "
              f"({c['step_stack_kind']}"
              + (f"; the step's own frame, it also calls {', '.join(c['step_callees'])}" if c["step_callees"]
                 else ", calls nothing: the whole stack use")
              + f"); instance struct {c['instance_bytes']} B."]
    elif v.cortex_m4_note:
        L += ["", f"Cortex-M4F: {v.cortex_m4_note}."]
    return L


def _md_coverage(v: VariantResult) -> list[str]:
    """Table and structural coverage, the batched SIL, the PIL and the object-code rules."""
    L = []
    if v.coverage is not None:
        c = v.coverage
        L += ["", f"Coverage (verify/coverage.py; closed-loop scenarios plus {len(v.directed)} directed "
              "open-loop vectors, each also compared bit for bit): rows selected "
              f"{len(c.rows_selected)}/{c.rows_total} ({c.rows_pct:.0f} %), nonzero coefficients observable "
              f"(a one-ulp change changes a compared bit) {c.coefficients_total - len(c.unobserved)}/"
              f"{c.coefficients_total} ({c.coefficients_pct:.1f} %)"
              + (f", {c.not_read} zero padding slots after the rows' last nonzero R not read by the step"
                 if c.not_read else "") + ", status and path coverage "
              f"{len(v.paths_seen)}/{len(v.paths_seen) + len(v.paths_missed)}."]
        for item in [*c.unselected, *(f"{u}: not observable" for u in c.unobserved),
                     *(f"{p}: not seen" for p in v.paths_missed)]:
            L.append(f"- **uncovered**: {item}")
    if v.structural is not None:
        L += ["", v.structural.format().rstrip("\n")]
    elif v.structural_note:
        L += ["", f"Structural coverage: {v.structural_note}."]
    if v.batch:
        L += ["", f"Batched SIL ({v.batch_note}): " + "; ".join(
            f"{b['scenario']} {'bit-exact' if b['bit_exact'] else 'MISMATCH ' + str(b['mismatch'])}"
            for b in v.batch) + "."]
    elif v.batch_note:
        L += ["", f"Batched SIL: {v.batch_note}."]
    if v.pil is not None:
        L += ["", v.pil.format().rstrip("\n"), "", f"PIL vectors: {v.pil_note}."]
    elif v.pil_note:
        L += ["", f"Processor-in-the-loop (Cortex-M): {v.pil_note}."]
    if v.objects or v.objects_notes:
        L += ["", "Object-code rules (no writable static data, undefined symbols only memset/memcpy, "
              "step stack bounded; verify/objects.py):", ""]
        L += _md_table(("target", "writable data", "undefined", "step stack [B]", "verdict"),
                       [(o.target, ", ".join(f"{k} {n} B" for k, n in o.writable.items()) or "none",
                         ", ".join(o.undefined) or "none", str(o.step_stack),
                         "ok" if o.ok else "; ".join(o.violations)) for o in v.objects])
        L += [f"- {n}" for n in v.objects_notes]
    return L


def _num(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
    return x


def _clean(obj):
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if hasattr(obj, "item") and not isinstance(obj, (str, bytes)):
        try:
            return _num(obj.item())
        except (TypeError, ValueError):
            pass
    return _num(obj)


def _scenario_dict(s: ScenarioResult) -> dict:
    return {
        "scenario": s.scenario, "description": s.description, "samples": s.samples, "ran": s.ran,
        "bit_exact": s.bit_exact, "mismatch": s.mismatch.to_dict() if s.mismatch else None,
        "saturated": s.saturated, "status_bits_seen": s.status_seen,
        "per_step_vs_design": s.per_step.to_dict() if s.per_step else None,
        "per_step_other_type_vs_design": s.per_step_other.to_dict() if s.per_step_other else None,
        "closed_loop": [c.to_dict() for c in s.closed_loops],
        "arm": s.arm, "arm_ok": s.arm_ok, "checked_on": s.checked_on, "ok": s.ok,
    }


def report_json(rep: VerifyReport) -> str:
    data = {
        "config": rep.config, "c_dir": rep.c_dir, "plant": rep.plant, "arm": rep.arm, "ok": rep.ok,
        "verdict": _verdict(rep),
        "exit_status": rep.exit_status, "notes": rep.notes,
        "variants": [{
            "prefix": v.variant.prefix, "method": v.variant.method, "numeric_type": v.variant.numeric_type,
            "provenance": v.variant.provenance, "interface_problems": v.problems, "ok": v.ok,
            "fault": None if v.fault is None else v.fault.to_dict(),
            "other_type": v.other_type, "golden": v.golden.to_dict() if v.golden else None,
            "golden_note": v.golden_note, "golden_written": v.golden_written,
            "cortex_m4": v.cortex_m4, "cortex_m4_note": v.cortex_m4_note,
            "objects": [{"target": o.target, "writable": o.writable, "undefined": list(o.undefined),
                         "step_stack": o.step_stack, "violations": list(o.violations), "ok": o.ok}
                        for o in v.objects],
            "objects_notes": v.objects_notes,
            "pil": None if v.pil is None else v.pil.as_dict(), "pil_note": v.pil_note,
            "batch": v.batch, "batch_note": v.batch_note, "branches": _branches_dict(v),
            "structural": None if v.structural is None else v.structural.as_dict(),
            "structural_note": v.structural_note,
            "coverage": None if v.coverage is None else {
                "rows_total": v.coverage.rows_total, "rows_selected": list(v.coverage.rows_selected),
                "coefficients_total": v.coverage.coefficients_total, "unobserved": list(v.coverage.unobserved),
                "padding_not_read": v.coverage.not_read,
                "unselected": list(v.coverage.unselected), "paths_seen": list(v.paths_seen),
                "paths_missed": list(v.paths_missed), "directed_vectors": len(v.directed),
                "directed_mismatches": [m.to_dict() for _, _, m in v.directed if m is not None]},
            "scenarios": [_scenario_dict(s) for s in v.scenarios],
        } for v in rep.variants],
        "assurance": None if rep.assurance is None else _assurance_dict(rep.assurance),
    }
    return json.dumps(_clean(data), indent=2) + "\n"


def _assurance_dict(a) -> dict:
    from verify.static.assurance import assurance_dict

    return assurance_dict(a)


def report_files(rep: VerifyReport, out_dir: Path | str) -> dict[Path, str]:
    """``{path: text}`` of verify_report.md and verify_report.json in ``out_dir`` (write them atomically)."""
    out_dir = Path(out_dir)
    return {out_dir / "verify_report.md": report_markdown(rep), out_dir / "verify_report.json": report_json(rep)}
