"""The report's pages: what each shows, decided here; the Jinja templates beside this module lay it out."""

from __future__ import annotations

import hashlib
import re
from dataclasses import asdict
from pathlib import Path

import jinja2
from pygments.formatters import HtmlFormatter

from codegen.base.resources import package_path
from verify.html.csource import source_table
from verify.html.ctrace import function_lines
from verify.html.deviations import read_deviations
from verify.html.evidence import ReportInputs, VariantEvidence
from verify.html.figures import margins_svg, poles_svg
from verify.html.interface import read_interface
from verify.html.trace import VariantTrace, trace_variant
from verify.html.verdicts import FAIL, NOT_RUN, PASS, Verdict, verdicts

__all__ = ["render_report", "NAV"]

NAV = (("index.html", "Summary"), ("interface.html", "Code interface"), ("traceability.html", "Traceability"),
       ("verification.html", "Verification"), ("assurance.html", "Assurance"), ("design.html", "Design"))

# Where the generated step is specified: the numbered list of docs/controller-step.md ("Controller step, exactly").
SPEC = "docs/controller-step.md § The steps, step"

ASSUMPTIONS = (
    ("IEEE-754 binary32 (float) / binary64 (double) arithmetic, round to nearest even; FLT_EVAL_METHOD == 0 "
     "(no x87 excess precision)",
     "the SIL runs compare raw bits with the twin on the host, ARMv7 (qemu-user) and every Cortex-M (PIL); "
     "the header's static checks of FLT_EVAL_METHOD and the type sizes"),
    ("No fused multiply-add contraction: every product rounded before the sum (-ffp-contract=off)",
     "every build of the verifier uses -ffp-contract=off (flags listed on the summary); the bit-exact runs on "
     "FMA-capable targets (Cortex-M4F/M7 FPU) would differ otherwise"),
    ("Two's complement integers, arithmetic right shift of negative values (fixed point)",
     "the fixed-point twin's integer operations against the C on every target; the Frama-C run flags "
     "signed overflow and shifts of negative values as alarms"),
    ("stdint.h exact-width types and bool (C99); no heap, no writable static data",
     "object-code rules per target: no .data/.bss, undefined symbols only memset/memcpy, bounded step stack"),
    ("The table is read-only and placed as one object; its layout is the header's struct",
     "image check (codegen verify --elf/--hex) of a linked or flashed table against the design; the A2L's "
     "DWARF cross-check"),
)


def _env() -> jinja2.Environment:
    return jinja2.Environment(loader=jinja2.FileSystemLoader(str(package_path("verify.html.templates"))),
                              undefined=jinja2.StrictUndefined, autoescape=True, keep_trailing_newline=True,
                              trim_blocks=True, lstrip_blocks=True)


def _g(x, digits: int = 3) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.{digits}g}" if abs(x) >= 1e-3 or x == 0 else f"{x:.{digits}e}"
    return str(x)


def _verdict_rows(vs: list[Verdict]) -> list[dict]:
    css = {PASS: "pass", FAIL: "fail", NOT_RUN: "notrun"}
    return [{**asdict(v), "css": css[v.verdict]} for v in vs]


def _label(kind: str, index: int) -> str:
    return "T" if kind == "T" else f"{kind}{index}"


def _coef_rows(ev: VariantEvidence, tr: VariantTrace) -> list[dict]:
    return [{**asdict(c), "label": _label(c.kind, c.index), "design_anchor": f"design-{c.anchor}",
             "design_text": f"{c.design!r}"} for c in tr.coefficients]


def _tools(data: dict) -> list[dict]:
    out = []
    arm = data.get("arm", "")
    out.append({"what": "ARMv7 replay", "version": arm.split(" -")[0] if arm else "-", "flags": arm})
    for v in data["variants"]:
        st = v.get("structural") or {}
        for name, version in sorted((st.get("tools") or {}).items()):
            flags = " ".join((st.get("flags") or {}).get(name, []))
            out.append({"what": f"structural coverage ({v['prefix']})", "version": version, "flags": flags})
        pil = v.get("pil") or {}
        for t in pil.get("targets", []):
            out.append({"what": f"PIL {t['target']} ({v['prefix']})", "version": f"qemu-system-arm -M {t['machine']}",
                        "flags": " ".join(t.get("cpu_flags", []) + pil.get("flags", []))})
        c = v.get("cortex_m4")
        if c:
            out.append({"what": f"Cortex-M4F object ({v['prefix']})", "version": c["compiler"], "flags": c["flags"]})
    a = data.get("assurance") or {}
    for t in a.get("tools", []):
        out.append({"what": "static analysis", "version": f"{t['tool']} {t['version']}", "flags": " ".join(t["flags"])})
    for p in a.get("proofs", []):
        out.append({"what": f"proof ({p['prefix']})", "version": f"{p['tool']} {p['version']} ({p['provers']})",
                    "flags": " ".join(p["flags"])})
    return out


def _targets(ev: VariantEvidence) -> list[dict]:
    v = ev.verify
    out = []
    for o in v.get("objects", []):
        cm = v.get("cortex_m4") if o["target"] != "host" else None
        out.append({"target": o["target"], "text": cm["text"] if cm else "-", "rodata": cm["rodata"] if cm else "-",
                    "writable": sum(o["writable"].values()), "stack": o["step_stack"], "instructions": "-",
                    "source": "object-code rules", "link": f"verification.html#{ev.prefix}-objects"})
    for t in (v.get("pil") or {}).get("targets", []):
        sz, ins = t.get("sizes") or {}, t.get("instructions")
        out.append({"target": f"{t['target']} (PIL)", "text": sz.get("text", "-"), "rodata": sz.get("rodata", "-"),
                    "writable": sz.get("data", 0) + sz.get("bss", 0), "stack": t.get("step_stack", "-"),
                    "instructions": f"{ins[1]:.1f} / {ins[2]}" if ins else "-", "source": "PIL run",
                    "link": f"verification.html#{ev.prefix}-pil"})
    return out


def _interface(ev: VariantEvidence, c_dir: Path) -> dict:
    iface = read_interface(c_dir, (ev.files["h"], ev.files["tables_h"]), ev.prefix)
    defs = function_lines(ev.texts[ev.files["c"]])
    funcs = [{**asdict(f), "defined": defs.get(f.name)} for f in iface.functions]
    return {"prefix": ev.prefix, "c": ev.files["c"], "tables_c": ev.files["tables_c"],
            "interface": {"functions": funcs, "structs": iface.structs, "compiler": iface.compiler},
            "table_bytes": ev.ctx["table_bytes"], "targets": _targets(ev)}


def _blocks(ev: VariantEvidence, tr: VariantTrace) -> list[dict]:
    out = []
    for b in tr.blocks:
        steps = "–".join(str(s) for s in (b.steps[0], b.steps[-1])) if len(b.steps) > 1 else str(b.steps[0])
        cov = ("every line executed" if not b.uncovered else "NOT executed: lines " + ", ".join(map(str, b.uncovered)))
        if not ev.verify.get("structural"):
            cov = "not measured"
        out.append({**asdict(b), "steps_text": steps, "spec": f"{SPEC} {steps}",
                    "flags": ", ".join(b.status_bits) or "none",
                    "scenarios": ", ".join(b.scenarios) or "none", "coverage": cov})
    return out


def _trace_ctx(ev: VariantEvidence, tr: VariantTrace) -> dict:
    scal = [{"name": n, "line": ln, "literal": lit, "uses": tr.scalar_uses.get((n,), [])} for n, ln, lit in tr.scalars]
    ok = not tr.problems
    n = len(tr.coefficients) + len(tr.scalars)
    check = (f"All {n} values of {ev.files['tables_c']} equal the design as the C stores it (checked literal by "
             f"literal when this report was made)." if ok else "MISMATCH: " + "; ".join(tr.problems))
    return {"prefix": ev.prefix, "c": ev.files["c"], "tables_c": ev.files["tables_c"], "blocks": _blocks(ev, tr),
            "coefficients": _coef_rows(ev, tr), "scalars": scal, "check": check}


def _pstep(p: dict | None) -> str:
    if not p:
        return "-"
    worst = p["worst_abs_du"]
    return f"{_g(worst)} (≤ {_g(p['bound_at_worst'] if worst else p['max_bound'])})"


def _verification_ctx(ev: VariantEvidence) -> dict:
    v = ev.verify
    scen = [{"scenario": s["scenario"], "description": s.get("description", ""), "samples": s["samples"],
             "bit_exact": "yes" if s["bit_exact"] else "NO", "per_step": _pstep(s.get("per_step_vs_design")),
             "saturated": s["saturated"], "arm": s.get("arm", ""), "ok": s["ok"]} for s in v.get("scenarios", [])]
    mism = [f"Mismatch in {s['scenario']}: {s['mismatch']}" for s in v.get("scenarios", []) if s.get("mismatch")]
    g = v.get("golden")
    golden = (v.get("golden_note") or "not compared") if g is None else (
        f"{Path(g['path']).name}: {g['samples']} samples, " + ("identical." if g["ok"] else
                                                              f"{g['differing']} differ; first: {g['first']}."))
    c = v.get("coverage")
    cov, gaps = "not measured", []
    if c:
        cov = (f"Rows selected {len(c['rows_selected'])}/{c['rows_total']}, nonzero coefficients observable (a one-ulp "
               f"change changes a compared bit) {c['coefficients_total'] - len(c['unobserved'])}/"
               f"{c['coefficients_total']}, status and path coverage {len(c['paths_seen'])}/"
               f"{len(c['paths_seen']) + len(c['paths_missed'])}; {c['directed_vectors']} directed vectors.")
        gaps = [*c["unselected"], *(f"{u}: not observable" for u in c["unobserved"]),
                *(f"{p}: not seen" for p in c["paths_missed"])]
    st = v.get("structural")
    structural = v.get("structural_note") or "not measured"
    mcdc = []
    if st:
        structural = (f"Statements {st['lines']['covered']}/{st['lines']['total']}, branches "
                      f"{st['branches']['covered']}/{st['branches']['total']} over {st['vectors']} vectors "
                      f"({st['samples']} samples; gcc --coverage and gcovr).")
        m = st.get("mcdc") or {}
        if m:
            structural += f" MC/DC {m['shown']}/{m['conditions']} conditions of {m['decisions']} decisions (clang, llvm-cov)."
        mcdc = [{"file": d["file"], "line": d["line"], "text": d["text"],
                 "conditions": [{"index": k["index"], "text": k["text"], "shown": k["shown"],
                                 "pair": " / ".join(map(str, k["pair"] or [])) or (k.get("reason") or "-")}
                                for k in d["conditions"]]} for d in m.get("records", [])]
    pil = []
    for t in (v.get("pil") or {}).get("targets", []):
        ins, sz = t.get("instructions"), t.get("sizes") or {}
        pil.append({"target": t["target"], "machine": t["machine"], "samples": t["samples"],
                    "result": t.get("error") or t.get("mismatch") or "bit-exact",
                    "ok": not (t.get("error") or t.get("mismatch")),
                    "instructions": f"{ins[0]} / {ins[1]:.1f} / {ins[2]}" if ins else "-",
                    "stack": t.get("step_stack", "-"),
                    "sizes": " / ".join(str(sz.get(k, "-")) for k in ("text", "rodata", "data", "bss"))})
    objects = [{"target": o["target"], "writable": ", ".join(f"{k} {n} B" for k, n in o["writable"].items()) or "none",
                "undefined": ", ".join(o["undefined"]) or "none", "step_stack": o["step_stack"], "ok": o["ok"],
                "verdict": "ok" if o["ok"] else "; ".join(o["violations"])} for o in v.get("objects", [])]
    batch = "; ".join(f"{b['scenario']}: {b['instances']} x {b['samples']} "
                      f"{'bit-exact' if b['bit_exact'] else 'MISMATCH'}" for b in v.get("batch", []))
    br = v.get("branches") or {}
    measured: dict = {}
    for c in br.get("target_coverage", []):
        measured.setdefault((c["file"], c["line"]), []).append(
            f"{c['target']}: {len(c['lines_executed'])}/{len(c['lines_with_code'])}")
    branches = [{**b, "functions": ", ".join(b["functions"]), "compiled_by": ", ".join(b["compiled_by"]),
                 "measured": "; ".join(measured.get((b["file"], b["line"]), [])) or "-"}
                for b in br.get("target_only", [])]
    branches_note = (f"Compiled by each target's own preprocessor; outputs compared on "
                     f"{', '.join(br.get('compared_on', [])) or 'no target'}." if "target_only" in br
                     else br.get("note") or "not analysed")
    return {"prefix": ev.prefix, "c": ev.files["c"], "problems": v.get("interface_problems", []), "scenarios": scen,
            "branches": branches, "branches_note": branches_note,
            "mismatches": mism, "golden": golden, "coverage": cov, "coverage_gaps": gaps, "structural": structural,
            "mcdc": mcdc, "pil": pil, "pil_note": v.get("pil_note", ""), "objects": objects,
            "objects_notes": v.get("objects_notes", []), "batch": batch}


def _slug(*parts) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", "-".join(str(p) for p in parts))


def _harness_file(prefix_of: dict[str, str], prop_file: str, prefix: str) -> str:
    return prefix_of.get(prefix, prop_file) if prop_file.endswith("proof_harness.c") else prop_file


def _assurance_ctx(inputs: ReportInputs) -> dict:
    a = inputs.verify.get("assurance") or {}
    devs = read_deviations(inputs.record) if inputs.record else []
    finding_at = {}
    tools = []
    for t in a.get("tools", []):
        rows = []
        for f in t.get("findings", []):
            anchor = _slug("finding", t["tool"], f["file"], f["line"], f["rule"])
            finding_at.setdefault((f["file"], f["line"], f["rule"]), anchor)
            dev = next((_slug("dev", d.rule) for d in devs if d.rule == f["rule"] and any(
                loc.file == f["file"] and loc.line == f["line"] for loc in d.locations)), None)
            rows.append({**f, "anchor": anchor, "deviation": dev if f.get("documented") else None})
        c = t["counts"]
        tools.append({**t, "flags": " ".join(t["flags"]), "files": ", ".join(t["files"]), "findings": rows,
                      "counts": f"{c['findings']} findings, {c['documented']} documented, {c['undocumented']} "
                                f"undocumented, {c['stale']} stale record entries."})
    deviations = [{**asdict(d), "anchor": _slug("dev", d.rule),
                   "locations": [{**asdict(loc), "finding": finding_at.get((loc.file, loc.line, loc.rule))}
                                 for loc in d.locations]} for d in devs]
    harness = {ev.prefix: ev.harness for ev in inputs.variants if ev.harness}
    proofs = []
    for p in a.get("proofs", []):
        c = p["counts"]
        props = [{**q, "file": _harness_file(harness, q["file"], p["prefix"]), "valid": q["status"] == "valid",
                  "anchor": _slug("prop", p["prefix"], k)} for k, q in enumerate(p.get("properties", []))]
        proofs.append({**p, "flags": " ".join(p["flags"]), "harness": harness.get(p["prefix"], "-"),
                       "counts": f"{c['valid']}/{c['properties']} properties valid, {c['unknown']} unknown, "
                                 f"{c['invalid']} invalid, {c['alarms']} alarms", "properties": props,
                       "seconds": f"{p['seconds']:.1f}"})
    return {"tools": tools, "deviations": deviations, "proofs": proofs, "skipped": a.get("skipped", ""),
            "failures": a.get("failures", [])}


def _design_ctx(ev: VariantEvidence, tr: VariantTrace) -> tuple[dict, dict[str, str]]:
    coefs = _coef_rows(ev, tr)
    rows = []
    for k, r in enumerate(ev.rows):
        rows.append({"row": k, "d": r.d, "hi": r.hi, "hp": r.hp, "anchor": f"{ev.prefix}-d{r.d}",
                     "gamma": ", ".join(_g(x, 6) for x in r.gamma), "rho": _g(r.spectral_radius, 6),
                     "gm": _g(r.gain_margin, 4), "pm": f"{_g(r.phase_margin_deg, 4)}°",
                     "poles": ", ".join(f"{p.real:.4f}{p.imag:+.4f}j" for p in (r.poles or ())),
                     "coefficients": [c for c in coefs if c["row"] == k]})
    poles, margins = f"figures/{ev.prefix}_poles.svg", f"figures/{ev.prefix}_margins.svg"
    figs = {poles: poles_svg(ev.rows, f"{ev.prefix}: closed-loop poles"),
            margins: margins_svg(ev.rows, f"{ev.prefix}: margins")}
    return ({"prefix": ev.prefix, "method": ev.method, "lam": _g(ev.ctx.get("lam", ev.rows[0].lam), 6),
             "tables_c": ev.files["tables_c"], "rows": rows, "poles_svg": poles, "margins_svg": margins}, figs)


def _source_pages(inputs: ReportInputs, traces: dict[str, VariantTrace], assurance: dict) -> dict[str, str]:
    """``{file name: <table> html}`` of every C file and harness, with the notes that link out of each line."""
    notes: dict[str, dict[int, list[str]]] = {}
    classes: dict[str, dict[int, str]] = {}

    def note(file: str, line: int, html: str, cls: str | None = None) -> None:
        notes.setdefault(file, {}).setdefault(line, []).append(html)
        if cls:
            classes.setdefault(file, {})[line] = cls

    for ev in inputs.variants:
        tr = traces[ev.prefix]
        for c in tr.coefficients:
            note(ev.files["tables_c"], c.line, f'<a class="design" href="../design.html#design-{c.anchor}">'
                                              f'{_label(c.kind, c.index)} d={c.d}</a>')
        for c in tr.coefficients:
            if c.row == 0:
                for ln in c.uses:
                    note(ev.files["c"], ln, f'<a class="trace" href="../traceability.html#{c.anchor}">'
                                            f'reads {_label(c.kind, c.index)}</a>')
        for b in tr.blocks:
            note(ev.files["c"], b.first, f'<a class="block" href="../traceability.html#{b.anchor}">step '
                                         f'{"–".join(map(str, b.steps))}</a>')
        for u in (ev.verify.get("structural") or {}).get("uncovered_lines", []):
            note(u["file"], int(u["line"]), "not executed", "uncovered")
    for t in assurance["tools"]:
        for f in t["findings"]:
            note(f["file"], int(f["line"]), f'<a class="finding" href="../assurance.html#{f["anchor"]}">'
                                            f'{t["tool"]} {f["rule"]}</a>', "finding")
    for p in assurance["proofs"]:
        for q in p["properties"]:
            note(q["file"], int(q["line"]), f'<a class="prop" href="../assurance.html#{q["anchor"]}">'
                                            f'ACSL {q["status"]}</a>')
    out = {}
    for ev in inputs.variants:
        for name, text in ev.texts.items():
            out[name] = source_table(text, notes.get(name, {}), classes.get(name, {}))
    return out


def render_report(inputs: ReportInputs, c_dir: Path | str, studies: tuple[dict, ...] = ()) -> dict[str, str | bytes]:
    """``{relative path: content}`` of the whole report folder (pages, sources, figures, stylesheet)."""
    env = _env()
    data = inputs.verify
    traces = {ev.prefix: trace_variant(ev) for ev in inputs.variants}
    base = {"report_title": f"codegen report: {inputs.c_dir_name} against {inputs.config_name}",
            "nav": NAV, "tool": inputs.tool, "config_name": inputs.config_name,
            "config_sha256": inputs.config_sha256, "c_dir_name": inputs.c_dir_name, "root": ""}
    own = [Verdict("Table literals equal the design", ev.prefix, PASS if not traces[ev.prefix].problems else FAIL,
                   "; ".join(traces[ev.prefix].problems) or f"{len(traces[ev.prefix].coefficients)} coefficients",
                   f"traceability.html#{ev.prefix}-coefficients") for ev in inputs.variants]
    files = []
    for ev in inputs.variants:
        for name, text in ev.texts.items():
            files.append({"name": name, "lines": len(text.splitlines()),
                          "sha256": hashlib.sha256(text.encode()).hexdigest()})
    out: dict[str, str | bytes] = {}

    def page(name: str, template: str, **ctx) -> None:
        out[name] = env.get_template(template).render(**base, page=name, **ctx)

    page("index.html", "index.html.j2", title="Summary", ok=bool(data["ok"]), exit_status=data.get("exit_status"),
         verdict=data.get("verdict", "PASS" if data["ok"] else "FAIL"),
         trace_ok=all(o.verdict == PASS for o in own), plant=data.get("plant", ""),
         variants=[{"prefix": ev.prefix, "method": ev.method, "numeric_type": ev.numeric_type,
                    "sha256": ev.ctx["sha256"]} for ev in inputs.variants],
         verdicts=_verdict_rows(verdicts(data)), own=_verdict_rows(own), notes=data.get("notes", []),
         tools=_tools(data), files=files)
    page("interface.html", "interface.html.j2", title="Code interface",
         variants=[_interface(ev, Path(c_dir)) for ev in inputs.variants], assumptions=ASSUMPTIONS)
    page("traceability.html", "traceability.html.j2", title="Traceability",
         variants=[_trace_ctx(ev, traces[ev.prefix]) for ev in inputs.variants])
    page("verification.html", "verification.html.j2", title="Verification",
         variants=[_verification_ctx(ev) for ev in inputs.variants])
    assurance = _assurance_ctx(inputs)
    page("assurance.html", "assurance.html.j2", title="Assurance", **assurance)
    designs = []
    for ev in inputs.variants:
        ctx, figs = _design_ctx(ev, traces[ev.prefix])
        designs.append(ctx)
        out.update(figs)
    for s in studies:
        out.update(s["files"])
    page("design.html", "design.html.j2", title="Design and validation", variants=designs,
         studies=[{k: v for k, v in s.items() if k != "files"} for s in studies])
    for name, table in _source_pages(inputs, traces, assurance).items():
        about = f"{name}: {len(table.splitlines()) - 2} lines, with links from each line to its evidence."
        legend = "Red line numbers: code no vector executed. Notes link to the design entry, the trace, findings and proofs."
        out[f"src/{name}.html"] = env.get_template("source.html.j2").render(
            **{**base, "root": "../"}, page="", title=name, about=about, legend=legend, table=table)
    css = package_path("verify.html.templates", "report.css").read_text(encoding="utf-8")
    out["report.css"] = css + "\n/* C highlighting (Pygments) */\n" + HtmlFormatter().get_style_defs("td.code")
    return out
