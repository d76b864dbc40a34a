"""The verdict of every check of a verify run, read from verify_report.json (the report shows, it does not judge again)."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Verdict", "verdicts"]

PASS, FAIL, NOT_RUN = "PASS", "FAIL", "NOT RUN"


@dataclass(frozen=True)
class Verdict:
    """One line of the summary: the check, its variant (or ``""``), PASS / FAIL / NOT RUN, what it found, where the evidence is."""

    check: str
    variant: str
    verdict: str
    detail: str
    link: str


def _ok(flag: bool) -> str:
    return PASS if flag else FAIL


def _scenario_checks(p: str, v: dict) -> list[Verdict]:
    sc = v.get("scenarios", [])
    samples = sum(s.get("ran", 0) for s in sc)
    bad = [s["scenario"] for s in sc if not s.get("bit_exact")]
    out = [Verdict("SIL bit-exact (host)", p, _ok(bool(sc) and not bad),
                   f"{len(sc)} scenarios, {samples} samples" + (f"; differ: {', '.join(bad)}" if bad else ""),
                   f"verification.html#{p}-sil")]
    reg = [s["scenario"] for s in sc for k in ("per_step_vs_design", "per_step_other_type_vs_design")
           if s.get(k) and s[k].get("violations")]
    reg += [s["scenario"] for s in sc for c in s.get("closed_loop", []) if not c.get("ok", True)]
    out.append(Verdict("Regression against the design", p, _ok(not reg),
                       "per step and closed loop within the derived bounds" if not reg
                       else "beyond the bound: " + ", ".join(dict.fromkeys(reg)), f"verification.html#{p}-sil"))
    arm = [s.get("arm_ok") for s in sc]
    if any(a is False for a in arm):
        out.append(Verdict("ARMv7 replay (qemu-user)", p, FAIL, "; ".join(s["scenario"] for s in sc
                                                                          if s.get("arm_ok") is False),
                           f"verification.html#{p}-sil"))
    elif arm and all(a is True for a in arm):
        out.append(Verdict("ARMv7 replay (qemu-user)", p, PASS, f"{len(arm)} scenarios bit-exact",
                           f"verification.html#{p}-sil"))
    else:
        out.append(Verdict("ARMv7 replay (qemu-user)", p, NOT_RUN, sc[0].get("arm", "not run") if sc else "not run",
                           f"verification.html#{p}-sil"))
    return out


def _coverage_checks(p: str, v: dict) -> list[Verdict]:
    out = []
    c = v.get("coverage")
    if c is not None:
        gaps = [*c["unselected"], *c["unobserved"], *c["paths_missed"]]
        bad = c.get("directed_mismatches") or []
        out.append(Verdict("Table coverage (rows, coefficients, paths)", p, _ok(not gaps and not bad),
                           f"rows {len(c['rows_selected'])}/{c['rows_total']}, coefficients "
                           f"{c['coefficients_total'] - len(c['unobserved'])}/{c['coefficients_total']}, paths "
                           f"{len(c['paths_seen'])}/{len(c['paths_seen']) + len(c['paths_missed'])}"
                           + (f"; uncovered: {'; '.join(gaps)}" if gaps else ""), f"verification.html#{p}-coverage"))
    st, note = v.get("structural"), v.get("structural_note", "")
    if st is not None:
        m = st.get("mcdc") or {}
        full = (st["lines"]["covered"] == st["lines"]["total"] and st["branches"]["covered"] == st["branches"]["total"]
                and m.get("shown", 0) == m.get("conditions", 0) and st.get("disagreement") is None)
        out.append(Verdict("Structural coverage (statements, branches, MC/DC)", p,
                           _ok(full and not note.startswith("failed")),
                           f"statements {st['lines']['covered']}/{st['lines']['total']}, branches "
                           f"{st['branches']['covered']}/{st['branches']['total']}"
                           + (f", MC/DC {m['shown']}/{m['conditions']} conditions" if m else ""),
                           f"verification.html#{p}-structural"))
    else:
        out.append(Verdict("Structural coverage (statements, branches, MC/DC)", p,
                           FAIL if note.startswith("failed") else NOT_RUN, note or "not run",
                           f"verification.html#{p}-structural"))
    return out


def _target_checks(p: str, v: dict) -> list[Verdict]:
    out = []
    g = v.get("golden")
    out.append(Verdict("Golden vectors", p, NOT_RUN if g is None else _ok(g["ok"]),
                       v.get("golden_note") or "not compared" if g is None else
                       f"{g['samples']} samples, {g['differing']} differ", f"verification.html#{p}-golden"))
    pil, note = v.get("pil"), v.get("pil_note", "")
    if pil is not None:
        for t in pil["targets"]:
            res = t.get("error") or t.get("mismatch")
            sz = t.get("sizes") or {}
            writable = sz.get("data", 0) + sz.get("bss", 0)
            out.append(Verdict(f"PIL {t['target']}", p, _ok(not res and t.get("bit_exact", False) and not writable),
                               res or f"{t['samples']} samples bit-exact", f"verification.html#{p}-pil"))
    else:
        out.append(Verdict("PIL (Cortex-M)", p, FAIL if note.startswith("failed") else NOT_RUN, note or "not run",
                           f"verification.html#{p}-pil"))
    for o in v.get("objects", []):
        out.append(Verdict(f"Object rules {o['target']}", p, _ok(o["ok"]),
                           "; ".join(o["violations"]) or f"no writable data, step stack {o['step_stack']} B",
                           f"verification.html#{p}-objects"))
    for n in v.get("objects_notes", []):
        out.append(Verdict("Object rules", p, FAIL if n.startswith("failed") else NOT_RUN, n,
                           f"verification.html#{p}-objects"))
    br = v.get("branches")
    if br is not None and "target_only" in br:
        missing = br["not_exercised"]
        out.append(Verdict("Target-only branches exercised", p,
                           PASS if not missing else (FAIL if br["required"] else NOT_RUN),
                           "; ".join(missing) or f"{len(br['target_only'])} target-only branches, each compiled by a "
                                                 f"target the run compared on ({', '.join(br['compared_on'])})",
                           f"verification.html#{p}-branches"))
        cov, gaps = br.get("target_coverage", []), br.get("target_gaps", [])
        out.append(Verdict("Target-only code covered on its targets", p,
                           FAIL if gaps else (PASS if cov else NOT_RUN),
                           "; ".join(gaps) or (f"{sum(len(c['lines_executed']) for c in cov)}/"
                                               f"{sum(len(c['lines_with_code']) for c in cov)} lines with code "
                                               f"executed (PIL instruction trace)" if cov else
                                               "no Cortex-M target compiling it ran"),
                           f"verification.html#{p}-branches"))
    elif br is not None:
        out.append(Verdict("Target-only branches exercised", p, FAIL if br["note"].startswith("failed") else NOT_RUN,
                           br["note"], f"verification.html#{p}-branches"))
    for b in v.get("batch", []):
        out.append(Verdict(f"Batched SIL {b['scenario']}", p, _ok(b["bit_exact"]),
                           f"{b['instances']} x {b['samples']} samples", f"verification.html#{p}-sil"))
    return out


def verdicts(data: dict) -> list[Verdict]:
    """Every check of ``data`` (verify_report.json) in report order."""
    out = []
    for v in data["variants"]:
        p = v["prefix"]
        if v.get("interface_problems"):
            out.append(Verdict("Interface", p, FAIL, "; ".join(v["interface_problems"]), f"verification.html#{p}"))
            continue
        if v.get("fault"):
            out.append(Verdict("Host C ran without a fault", p, FAIL, str(v["fault"].get("kind", "fault")),
                               f"verification.html#{p}"))
        out += _scenario_checks(p, v) + _coverage_checks(p, v) + _target_checks(p, v)
    a = data.get("assurance")
    if a is None:
        out.append(Verdict("Static rules and proof", "", NOT_RUN, "; ".join(data.get("notes", [])) or "not run",
                           "assurance.html"))
        return out
    if a.get("skipped"):
        out.append(Verdict("Static rules", "", NOT_RUN, a["skipped"], "assurance.html"))
    for t in a.get("tools", []):
        c = t["counts"]
        out.append(Verdict(f"{t['tool']} ({t['version']})", "", _ok(t["passed"]),
                           f"{c['findings']} findings, {c['documented']} documented, {c['undocumented']} undocumented, "
                           f"{c['stale']} stale", f"assurance.html#tool-{t['tool']}"))
    for pr in a.get("proofs", []):
        c = pr["counts"]
        out.append(Verdict(f"Proof {pr['tool']} {pr['version']}", pr["prefix"], _ok(pr["proved"]),
                           f"{c['valid']}/{c['properties']} properties valid, {c['unknown']} unknown, "
                           f"{c['invalid']} invalid, {c['alarms']} alarms", f"assurance.html#proof-{pr['prefix']}"))
    out += [Verdict("Static tool ran", "", FAIL, f, "assurance.html") for f in a.get("failures", [])]
    return out
