"""The HTML report (verify.html): written by `codegen verify --html` and `codegen report`, opened in headless Chromium."""

import json
import os
import re
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from html_browser import check_report, chromium
from tools import need_tool

# One worker runs the whole module: its verify run (the fixture) is made once, not once per worker.
pytestmark = pytest.mark.xdist_group("html_report")

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "configs" / "dq250.toml"
DOCS_IMG = ROOT / "docs" / "img"


def _codegen(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "codegen", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd or ROOT)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """`codegen verify --html` on the committed default build (shortened long run), once for the module."""
    need_tool("cc")
    out = tmp_path_factory.mktemp("verify") / "out"
    proc = _codegen("verify", "--config", CONFIG, "--c-dir", ROOT / "generated_c", "--out", out, "--html",
                    "--long", 3000, "--target", "armv7,cortex-m4f,cortex-m0")
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return out


@pytest.fixture(scope="module")
def browser():
    with chromium() as driver:
        yield driver


def test_links_figures_and_console_are_clean(run, browser):
    assert (run / "html" / "index.html").is_file()
    assert check_report(browser, run / "html") == []


def test_the_checker_fails_on_a_missing_figure_a_dangling_anchor_and_a_console_error(run, browser, tmp_path):
    broken = tmp_path / "html"
    shutil.copytree(run / "html", broken)
    next((broken / "figures").glob("*_poles.svg")).unlink()
    index = broken / "index.html"
    index.write_text(index.read_text().replace('href="verification.html#clutch_gpc-pil"',
                                               'href="verification.html#nowhere"', 1))
    design = broken / "interface.html"
    design.write_text(design.read_text().replace("</main>", '<img src="data:image/png;base64,AAAA"></main>', 1))
    problems = check_report(browser, broken)
    assert any("poles.svg did not load" in p for p in problems), problems
    assert any("no anchor #nowhere" in p for p in problems), problems
    assert any("interface.html: figure data:image" in p for p in problems), problems


def _verdict_rows(browser, folder):
    browser.get((folder / "index.html").as_uri())
    rows = browser.execute_script("""return Array.from(document.querySelectorAll('#verdicts table:first-of-type tbody tr'))
        .map(r => Array.from(r.cells).map(c => c.textContent.trim()));""")
    result = browser.find_element("id", "result").text
    return rows, result


def test_summary_verdicts_equal_the_json_and_md_reports(run, browser):
    data = json.loads((run / "verify_report.json").read_text())
    md = (run / "verify_report.md").read_text()
    rows, result = _verdict_rows(browser, run / "html")
    verdict = {(r[0], r[1]): r[2] for r in rows}
    md_result = re.search(r"Result: \*\*(PASS|FAIL)\*\*", md).group(1)
    assert result.startswith(f"Result: {md_result}") and md_result == ("PASS" if data["ok"] else "FAIL")
    v = data["variants"][0]
    p = v["prefix"]
    assert verdict[("SIL bit-exact (host)", p)] == ("PASS" if all(s["bit_exact"] for s in v["scenarios"]) else "FAIL")
    for t in v["pil"]["targets"]:
        assert verdict[(f"PIL {t['target']}", p)] == ("PASS" if t["bit_exact"] else "FAIL")
    for o in v["objects"]:
        assert verdict[(f"Object rules {o['target']}", p)] == ("PASS" if o["ok"] else "FAIL")
    for t in data["assurance"]["tools"]:
        assert verdict[(f"{t['tool']} ({t['version']})", "")] == ("PASS" if t["passed"] else "FAIL")
    assert verdict[("Golden vectors", p)] == ("PASS" if v["golden"]["ok"] else "FAIL")
    # Every check the JSON holds a verdict for is on the page, and no FAIL hides behind an overall PASS.
    assert len(rows) >= 4 + len(v["pil"]["targets"]) + len(v["objects"]) + len(data["assurance"]["tools"])
    assert all(r[2] != "FAIL" for r in rows) == data["ok"]


def _float32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def test_a_coefficient_leads_to_its_c_line_and_design_entry_and_back(run, browser):
    from codegen.base.config import load_config
    from codegen.design.methods import design_method

    row, j = 3, 2  # R_2 of the row for d = 3
    design = design_method(load_config(CONFIG), "gain_scheduled").rows[row]
    folder = run / "html"
    browser.get((folder / "traceability.html").as_uri())
    browser.find_element("css selector", f"#clutch_gpc-r{row}-R{j} a.def").click()
    url = browser.current_url
    assert url.split("#")[0].endswith("src/clutch_gpc_tables.c.html"), url
    line = browser.find_element("id", url.split("#")[1]).text
    literals = re.findall(r"-?0x[0-9a-f.]+p[+-]\d+", line)
    # Row 3's R literals sit four to a line; R_2 is the second of the first line, as rounded from the design.
    assert float.fromhex(literals[j - 1]) == _float32(design.R[j])
    # The C line's note goes to the design entry in one click, and the entry back to the same C line.
    browser.find_element("css selector", f"#{url.split('#')[1]} a.design:nth-of-type({j})").click()
    entry_id = browser.current_url.split("#")[1]
    assert browser.current_url.split("#")[0].endswith("design.html") and entry_id == f"design-clutch_gpc-r{row}-R{j}"
    entry = browser.find_element("id", entry_id)
    assert repr(float(design.R[j])) in entry.text
    entry.find_element("css selector", "a.def").click()
    assert browser.current_url == url


def test_a_misra_deviation_leads_to_its_line(run, browser):
    folder = run / "html"
    browser.get((folder / "assurance.html").as_uri())
    first = browser.find_element("css selector", "#deviations .deviation table tbody tr")
    identifier = first.find_element("css selector", "code").text
    first.find_element("css selector", "a").click()
    page, anchor = browser.current_url.split("#")
    assert page.endswith("src/clutch_gpc.h.html")
    line = browser.find_element("id", anchor).text
    assert f"#define {identifier} " in line
    record = (ROOT / "generated_c" / "MISRA_DEVIATIONS.md").read_text()
    assert f"clutch_gpc.h:{anchor[1:]} | `{identifier}`" in record


def test_the_summary_screenshot_is_not_blank(run, browser, tmp_path):
    from matplotlib.image import imread

    browser.get((run / "html" / "index.html").as_uri())
    shot = tmp_path / "summary.png"
    browser.save_screenshot(str(shot))
    pixels = imread(shot)[..., :3]
    assert pixels.std() > 0.05 and len(np.unique(pixels.reshape(-1, 3), axis=0)) > 50
    if os.environ.get("CODEGEN_DOCS_SCREENSHOTS") == "1":
        DOCS_IMG.mkdir(exist_ok=True)
        shutil.copy(shot, DOCS_IMG / "report_summary.png")
        for page, name in (("traceability.html#clutch_gpc-coefficients", "report_traceability.png"),
                           ("src/clutch_gpc.c.html#L186", "report_source.png")):
            browser.get((run / "html").as_uri() + "/" + page)
            browser.save_screenshot(str(DOCS_IMG / name))


def test_the_report_is_byte_identical_for_the_same_inputs(run):
    from codegen.base.config import load_config
    from verify.html import html_report, read_verify_json

    data = read_verify_json(run / "verify_report.json")
    a = html_report(load_config(CONFIG), ROOT / "generated_c", data)
    b = html_report(load_config(CONFIG), ROOT / "generated_c", data)
    assert a == b
    on_disk = {str(p.relative_to(run / "html")): p.read_bytes() for p in (run / "html").rglob("*") if p.is_file()}
    assert {k: (v if isinstance(v, bytes) else v.encode()) for k, v in a.items()} == on_disk
    assert not any(re.search(rb"20\d\d-\d\d-\d\d", v if isinstance(v, bytes) else v.encode()) for v in a.values())


def test_an_edited_literal_fails_the_reports_own_trace_check(run, tmp_path):
    from codegen.base.config import load_config
    from verify.html import html_report, read_verify_json

    c_dir = tmp_path / "c"
    shutil.copytree(ROOT / "generated_c", c_dir)
    tables = c_dir / "clutch_gpc_tables.c"
    text = tables.read_text()
    lit = re.search(r"0x1\.74924ep-8f", text).group(0)
    tables.write_text(text.replace(lit, "0x1.74924fp-8f", 1))  # one ulp, the comment's digest untouched
    files = html_report(load_config(CONFIG), c_dir, read_verify_json(run / "verify_report.json"))
    index = files["index.html"]
    assert "Result: <strong>FAIL</strong>" in index and "own trace check FAILED" in index
    line = text[:text.index(lit)].count("\n") + 1
    assert f"clutch_gpc_tables.c:{line}: row 1 R1 is 0x1.74924fp-8f" in files["traceability.html"]


def test_bad_inputs_one_line_and_no_output(run, tmp_path):
    out = tmp_path / "rep"
    proc = _codegen("report", "--config", CONFIG, "--verify", tmp_path / "none", "--out", out)
    assert proc.returncode != 0 and "verify_report.json: not found" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not out.exists()
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "verify_report.json").write_text("{not json")
    proc = _codegen("report", "--config", CONFIG, "--verify", bad, "--out", out)
    assert proc.returncode != 0 and "not a readable verify report" in proc.stderr and not out.exists()
    # A verify run of another design: the digests disagree, named in one line.
    other = tmp_path / "other"
    other.mkdir()
    data = json.loads((run / "verify_report.json").read_text())
    data["variants"][0]["provenance"]["sha256"] = "0" * 64
    (other / "verify_report.json").write_text(json.dumps(data))
    proc = _codegen("report", "--config", CONFIG, "--c-dir", ROOT / "generated_c", "--verify", other, "--out", out)
    assert proc.returncode != 0 and "verified against design sha256:0000000000000000" in proc.stderr
    assert not out.exists()
    # The C of the fixed-point build against the float config's verify run: refused, nothing written.
    proc = _codegen("report", "--config", CONFIG, "--c-dir", ROOT / "generated_c" / "fixed", "--verify", run,
                    "--out", out)
    assert proc.returncode != 0 and len(proc.stderr.strip().splitlines()) == 1 and not out.exists()


def test_codegen_report_writes_the_same_report_as_verify_html(run, tmp_path):
    out = tmp_path / "rep"
    proc = _codegen("report", "--config", CONFIG, "--c-dir", ROOT / "generated_c", "--verify", run, "--out", out)
    assert proc.returncode == 0, proc.stderr
    for p in (run / "html").rglob("*"):
        if p.is_file():
            assert (out / p.relative_to(run / "html")).read_bytes() == p.read_bytes(), p
