"""Tests for verify.static.misra and codegen.emit.deviations: MISRA C:2012 on every variant, the deviation record exact.

Every delay method in both real types, unrolled and as loops, and a design
that takes the other template branches (d_min > 0: the low clamp; tau as
the age of the held measurement), through cppcheck's MISRA addon: every
finding is in the deviation record the build wrote beside the C, and every
record entry is a finding. Injected faults (an early return, a record row
removed or invented) make the check fail.
"""

from __future__ import annotations

import re
import shutil
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from tools import need_tool, other_branches_config

from codegen.emit.build import RECORD_NAME, render_output
from codegen.base.config import load_config
from codegen.emit.deviations import deviations, unused_macros
from verify.static.misra import parse_xml, read_record, run_misra

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "dq250.toml"


def render_variant_folders(tmp: Path) -> dict[str, Path]:
    """Folder name -> a folder of `codegen build --all` output, one per real type and step form, and one
    with the other template branches."""
    cfg = load_config(CONFIG)
    jobs = {f"{nt}_{'unrolled' if unroll else 'loops'}": (cfg, nt, unroll)
            for nt in ("float32", "float64") for unroll in (True, False)}
    jobs["float32_other_branches"] = (load_config(other_branches_config(tmp)), "float32", None)
    out = {}
    for name, (c, nt, unroll) in jobs.items():
        d = tmp / name
        d.mkdir()
        for file, text in render_output(c, True, analyse=False, numeric_type=nt, unroll=unroll).items():
            (d / file).write_text(text)
        out[name] = d
    return out


@pytest.fixture(scope="module")
def folders(tmp_path_factory) -> dict[str, Path]:
    return render_variant_folders(tmp_path_factory.mktemp("misra"))


@pytest.fixture(scope="module")
def results(folders):
    need_tool("cppcheck")
    with ThreadPoolExecutor(max_workers=2) as pool:
        return dict(zip(folders, pool.map(run_misra, folders.values())))


def test_the_folders_hold_every_template_branch(folders):
    texts = {name: {p.name: p.read_text() for p in d.iterdir()} for name, d in folders.items()}
    unrolled = [t["clutch_gpc_gs.c"] for n, t in texts.items() if "loops" not in n]
    assert all("loops unrolled by the generator" in c for c in unrolled)
    assert all("loops unrolled" not in t["clutch_gpc_gs.c"] for n, t in texts.items() if "loops" in n)
    other = texts["float32_other_branches"]["clutch_gpc_gs.c"]
    assert "d_hat < CLUTCH_GPC_GS_D_MIN" in other and "if (inst->seen) {" in other
    assert "typedef double" in texts["float64_loops"]["clutch_gpc_gs.h"]
    assert all(len([f for f in t if f.endswith(".c")]) == 10 for t in texts.values())  # with the fixed-point one


def test_every_variant_has_no_undocumented_misra_finding_and_no_stale_deviation(results):
    for name, r in results.items():
        print(name, r.summary())
        assert r.tool == "cppcheck-misra" and r.version.startswith("Cppcheck ")
        assert r.flags == ("--addon=misra", "--std=c99") and len(r.files) == 10
        assert not r.undocumented, name + ":\n" + "\n".join(f.text() for f in r.undocumented)
        assert not r.stale, (name, r.stale)
        assert r.passed
        # What remains is the documented interface-macro deviation (Rule 2.5), nothing else.
        assert r.documented and {f.rule for f in r.documented} == {"2.5"}
        assert all(f.file.endswith(".h") for f in r.documented)


def test_an_early_return_is_reported_as_rule_15_5_and_undocumented(folders, tmp_path):
    need_tool("cppcheck")
    c_dir = shutil.copytree(folders["float32_unrolled"], tmp_path / "c")
    p = c_dir / "clutch_gpc_gs.c"
    text = p.read_text()
    anchor = "    /* 7. Anti-windup"
    assert text.count(anchor) == 1
    p.write_text(text.replace(anchor, "    if (!in->new_measurement) {\n        return;\n    }\n" + anchor))
    line = text[:text.index(anchor)].count("\n") + 2  # the `return;`
    r = run_misra(c_dir)
    hits = [f for f in r.findings if f.rule == "15.5"]
    # Without the rules text the addon still names the rule by its number.
    assert [(f.file, f.line) for f in hits] == [("clutch_gpc_gs.c", line)], r.findings
    assert "rule-texts" in hits[0].message
    assert hits[0] in r.undocumented and not r.passed
    assert not r.stale  # the record's locations are in the headers, which did not move


def test_the_record_must_list_every_finding_and_nothing_else(folders, tmp_path):
    need_tool("cppcheck")
    c_dir = shutil.copytree(folders["float64_unrolled"], tmp_path / "c")
    rec = c_dir / RECORD_NAME
    text = rec.read_text()
    rows = [ln for ln in text.splitlines() if ln.startswith("| 2.5 | clutch_gpc_avg.h:")]
    assert rows
    removed = rows[0]
    invented = "| 2.5 | clutch_gpc_avg.h:2 | `NOT_A_MACRO` |"
    rec.write_text(text.replace(removed + "\n", invented + "\n"))
    r = run_misra(c_dir)
    file, line = removed.split("|")[2].strip().split(":")
    assert [(f.rule, f.file, f.line) for f in r.undocumented if f.rule == "2.5"] == [("2.5", file, int(line))]
    assert r.stale == ("2.5 clutch_gpc_avg.h:2",) and not r.passed
    # Without a record every finding is undocumented.
    rec.unlink()
    bare = run_misra(c_dir)
    assert bare.findings and not bare.documented and len(bare.undocumented) == len(bare.findings)


def test_the_committed_record_is_current():
    """generated_c/MISRA_DEVIATIONS.md is what the build writes (the drift check covers it)."""
    cfg = load_config(CONFIG)
    assert (ROOT / "generated_c" / RECORD_NAME).read_text() == render_output(cfg, analyse=False)[RECORD_NAME]


# --- without the tool ------------------------------------------------------------------

def test_unused_macros_ignore_comments_and_count_every_file():
    files = {
        "x.h": "#ifndef X_H\n#define X_H\n/** X_A is used in x.c */\n#define X_A 1u\n#define X_B 2u\n"
               "#define X_F(a) (a)\n#endif /* X_H */\n",
        "x.c": '#include "x.h"\nunsigned f(void) { return X_A; } /* X_B */\nconst char *s = "X_B";\n',
    }
    # Function-like macros count too (cppcheck reports them under 2.5 as well).
    assert unused_macros(files) == [("x.h", 5, "X_B"), ("x.h", 6, "X_F")]
    assert [(d.rule, d.file, d.line, d.symbol) for d in deviations([files])] == [("2.5", "x.h", 5, "X_B"),
                                                                                ("2.5", "x.h", 6, "X_F")]


def test_the_record_is_deterministic_and_reads_back():
    cfg = load_config(CONFIG)
    a = render_output(cfg, True, analyse=False)[RECORD_NAME]
    b = render_output(cfg, True, analyse=False)[RECORD_NAME]
    assert a == b and not re.search(r"\d{4}-\d{2}-\d{2}", a)  # no date
    rows = [ln for ln in a.splitlines() if ln.startswith("| 2.5 |")]
    assert rows and all("`CLUTCH_GPC_" in ln for ln in rows)


def test_read_record_and_parse_xml(tmp_path):
    rec = tmp_path / "r.md"
    rec.write_text("# x\n\n| rule | location | identifier |\n| --- | --- | --- |\n| 2.5 | a.h:47 | `A_X` |\n"
                   "| 10.8 | b.c:3 | `b` |\n")
    assert read_record(rec) == {("2.5", "a.h", 47), ("10.8", "b.c", 3)}
    xml = ('<?xml version="1.0" encoding="UTF-8"?>\n<results version="2"><cppcheck version="2.10"/><errors>'
           '<error id="misra-c2012-15.5" severity="style" msg="m"><location file="d/a.c" line="7" column="9"/>'
           '</error><error id="nullPointer" severity="error" msg="Null pointer dereference: p">'
           '<location file="a.c" line="3" column="1"/></error></errors></results>')
    got = parse_xml(xml)
    assert [(f.rule, f.file, f.line, f.column) for f in got] == [("15.5", "d/a.c", 7, 9),
                                                                 ("cppcheck:nullPointer", "a.c", 3, 1)]
