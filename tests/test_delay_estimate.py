"""The delay estimate without a division (codegen.emit.context.delay_reciprocals): the C's estimate, exhaustively.

The generated ``window_estimate`` is compiled with a driver that includes the
``.c`` (its functions are static) and runs it for every count 1..N and every
window sum 0..count·65535 (every sum the window can hold), against today's
formula ⌊(4·Σ + count)/(2·count)⌋ clamped to D_MIN..D_MAX, in C integers.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

from codegen.base.config import load_config, parse_config
from codegen.emit.build import render_files
from codegen.emit.context import delay_reciprocals
from tools import design_doc, need_tool

ROOT = Path(__file__).resolve().parents[1]

# Walks every count and every sum, calls the generated estimate and the formula, prints the first difference.
DRIVER = r"""
#include <stdio.h>
#include "{c}"

int main(void)
{{
    {p}_instance_t inst;
    unsigned long long n = 0u;
    uint32_t count;
    for (count = 0u; count <= {P}_WINDOW; ++count) {{
        uint32_t sum;
        uint32_t top = (count == 0u) ? 0u : count * 65535u;
        for (sum = 0u; sum <= top; ++sum) {{
            bool clamped = true;
            uint32_t want = {P}_D_MAX;
            bool want_clamped = false;
            uint32_t got;
            inst.tau_count = (uint16_t)count;
            inst.tau_sum = sum;
            got = {p}_window_estimate(&inst, &clamped);
            if (count > 0u) {{
                want = ((2u * (2u * sum)) + count) / (2u * count);
                if (want < {P}_D_MIN) {{ want = {P}_D_MIN; want_clamped = true; }}
                if (want > {P}_D_MAX) {{ want = {P}_D_MAX; want_clamped = true; }}
            }}
            if ((got != want) || (clamped != want_clamped)) {{
                printf("count %u sum %u: %u %d, formula %u %d\n", (unsigned)count, (unsigned)sum, (unsigned)got,
                       (int)clamped, (unsigned)want, (int)want_clamped);
                return 1;
            }}
            ++n;
        }}
    }}
    printf("%llu\n", n);
    return 0;
}}
"""


def _run(tmp_path: Path, files: dict[str, str], prefix: str, edit=None) -> subprocess.CompletedProcess:
    cc = need_tool("cc")
    for name, text in files.items():
        (tmp_path / name).write_text(edit(name, text) if edit else text)
    (tmp_path / "driver.c").write_text(DRIVER.format(c=f"{prefix}.c", p=prefix, P=prefix.upper()))
    exe = tmp_path / "driver"
    subprocess.run([cc, "-std=c99", "-O2", "-Wno-unused-function", "-I", str(tmp_path), str(tmp_path / "driver.c"),
                    str(tmp_path / f"{prefix}_tables.c"), "-o", str(exe)], check=True, capture_output=True, text=True)
    return subprocess.run([str(exe)], capture_output=True, text=True)


def _variant(window: int, d_min: int, d_max: int, numeric_type: str = "float32"):
    doc = design_doc(gpc={"d_min": d_min, "d_max": d_max, "schedule_window": window},
                     codegen={"numeric_type": numeric_type, "prefix": "est"},
                     network={"sc_delay": [d_min, d_min], "ca_delay": [d_min, d_min]})
    cfg = parse_config(doc, source="<test>")
    return render_files(cfg, analyse=False)


@pytest.mark.parametrize("numeric_type", ["float32", "fixed"])
def test_the_shipped_estimate_is_the_formula_for_every_sum_and_count(tmp_path, numeric_type):
    cfg = load_config(ROOT / "configs" / "dq250.toml")
    files = render_files(cfg, numeric_type=numeric_type, analyse=False)
    assert "recip[" in files["clutch_gpc.c"] and " / (2u * count)" not in files["clutch_gpc.c"]
    r = _run(tmp_path, files, "clutch_gpc")
    assert r.returncode == 0, r.stdout
    n = cfg.gpc.schedule_window
    assert int(r.stdout) == 1 + sum(c * 65535 + 1 for c in range(1, n + 1))


@pytest.mark.parametrize("window, d_min, d_max", [(1, 0, 0), (7, 2, 5), (23, 0, 30), (40, 3, 63)])
def test_other_windows_and_clamps_are_the_formula_too(tmp_path, window, d_min, d_max):
    files = _variant(window, d_min, d_max)
    assert delay_reciprocals(window, d_max) is not None and "recip[" in files["est.c"]
    r = _run(tmp_path, files, "est")
    assert r.returncode == 0, r.stdout


def test_a_window_the_table_cannot_serve_keeps_the_division(tmp_path):
    assert delay_reciprocals(1000, 12) is None
    files = _variant(1000, 0, 12)
    assert "recip[" not in files["est.c"] and " / (2u * count)" in files["est.c"]


def test_one_reciprocal_one_less_is_found(tmp_path):
    """The check fails on an injected fault: M[2] = ceil(2^K / 6) - 1 gives a wrong estimate somewhere."""
    cfg = load_config(ROOT / "configs" / "dq250.toml")
    files = render_files(cfg, analyse=False)
    k, m = delay_reciprocals(cfg.gpc.schedule_window, cfg.gpc.d_max)

    def edit(name, text):
        if name != "clutch_gpc.c":
            return text
        old = f"{m[1]}u, {m[2]}u, "
        assert text.count(old) == 1
        return text.replace(old, f"{m[1]}u, {m[2] - 1}u, ")

    r = _run(tmp_path, files, "clutch_gpc", edit)
    assert r.returncode == 1 and r.stdout.startswith("count 3 ")


def test_the_reciprocal_rule_over_many_windows_and_delays():
    """delay_reciprocals itself, for x up to the clamp (beyond it min(x, top) = top), in exact integers."""
    for window in (*range(1, 33), 64, 100):
        for d_max in (0, 1, 5, 12, 31, 100):
            found = delay_reciprocals(window, d_max)
            if found is None:
                continue
            k, m = found
            for c in range(1, window + 1):
                top = (d_max + 1) * 2 * c
                x = np.arange(top + 1, dtype=np.uint64)
                prod = x * np.uint64(m[c - 1])
                assert int(prod.max()) < 1 << 32
                assert np.array_equal(prod >> np.uint64(k), x // np.uint64(2 * c)), (window, d_max, c)
