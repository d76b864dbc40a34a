"""Benchmark: instructions per step of the fixed-point step against the float32 step, on Cortex-M0, M3 and M4F.

Run as ``python bench/bench_fixed.py [CONFIG] [--samples N] [--no-profile]``.
Prints figures; asserts nothing.

One run, one config (default ``configs/dq250.toml``, its method): the
fixed-point and the float32 variant are rendered into temporary folders
(:func:`codegen.emit.build.render_files`), each runs the closed loop of the
``prbs`` scenario on the host (the SIL loop, bit-exact with its twin), and
the recorded controller inputs of that run are replayed on the bare-metal
images of :mod:`verify.targets.pil` under ``qemu-system-arm``: the fixed point and
float32 through soft float on the Cortex-M0 and M3, float32 (and, for
reference, fixed point) on the Cortex-M4F. Instructions are counted per
step by the PIL's TCG plugin (QEMU models no cycles: instructions, not
cycles); each replay is also compared bit for bit with the twin.

Printed per (target, variant): mean/max instructions per step, the
controller's code size (text, rodata), the step's stack (own frame and the
measured high-water mark with callees) and the run-time helpers it calls;
then the ratios (the issue's target: float32 soft / fixed >= 10 on the M0),
and, unless ``--no-profile``, where the fixed-point step's instructions go on
the Cortex-M0: a single-step QEMU trace of a few steps, attributed to the
functions of the image (the step's own code, the product helper,
``__aeabi_uidiv``, ...). One more M0 row builds the fixed-point C with
``-U__thumb__``, which compiles out the Thumb-1 branch of the product helper
(``templates/gpc_fixed.c.j2``): the plain product, a call of libgcc's
``__aeabi_lmul`` per term, as the helper was before.
"""

from __future__ import annotations

import argparse
import bisect
import re
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path


sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from codegen.emit.build import render_files  # noqa: E402
from codegen.base.config import load_config  # noqa: E402
from verify.targets import expected, pil, runner_io
from verify.binding.cbuild import build_module  # noqa: E402
from verify.binding.numeric import codec_of  # noqa: E402
from verify.targets.pil import build as pbuild  # noqa: E402
from verify.sil.scenarios import default_scenarios  # noqa: E402
from verify.sil.loop import make_plant, run_sil  # noqa: E402
from verify.binding.twin import CBinding, make_twin  # noqa: E402

__all__ = ["main"]

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_CONFIG = ROOT / "configs" / "dq250.toml"
SCENARIO = "prbs"
RUNS = (("cortex-m0", "fixed"), ("cortex-m0", "float32"), ("cortex-m3", "fixed"), ("cortex-m3", "float32"),
        ("cortex-m4f", "float32"), ("cortex-m4f", "fixed"))
# For comparison: the fixed-point C on the M0 with the product helper's Thumb-1 branch compiled out
# (-U__thumb__: the plain product in the accumulator type, i.e. a call of libgcc's __aeabi_lmul).
PLAIN_PRODUCT = ("cortex-m0", "fixed", ("-U__thumb__",))
PROFILE_STEPS = 20


def _render(cfg, method: str, numeric_type: str, root: Path) -> Path:
    d = root / numeric_type
    d.mkdir()
    for name, text in render_files(cfg, method, cfg.codegen.prefix, numeric_type=numeric_type,
                                   analyse=False).items():
        (d / name).write_text(text)
    return d


def _record(cfg, method: str, numeric_type: str, c_dir: Path, build_root: Path, n: int):
    """The SIL run of the scenario on the host: the controller's recorded inputs and the twin's answers."""
    module = build_module(c_dir, prefixes=[cfg.codegen.prefix], build_root=build_root)
    b = CBinding(module, cfg.codegen.prefix, numeric_type)
    twin = make_twin(cfg, method, numeric_type)
    (sc,) = default_scenarios(cfg, long_n=0, only=(SCENARIO,))
    run = run_sil(b, twin, make_plant(cfg), sc, u0=cfg.model.u0, y0=cfg.model.y0)
    k = min(n, run.n)
    vectors = {"y": run.y_in[:k], "tau": run.tau[:k], "new": run.new[:k], "r": run.r_in[:k]}
    codec = codec_of(twin)
    reset = {"u0": codec.u_arg(cfg.model.u0), "y0": codec.y_arg(cfg.model.y0)}
    want = expected.twin_outputs(make_twin(cfg, method, numeric_type), **vectors, **reset, state=True)
    return run, vectors, reset, want


def _functions(elf: Path) -> tuple[list[int], list[tuple[int, int, str]]]:
    nm = pbuild.find_tool(pbuild.BARE_NM)
    out = subprocess.run([nm, "-S", "--defined-only", str(elf)], capture_output=True, text=True, check=True).stdout
    by_addr: dict[int, tuple[int, int, str]] = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) in (3, 4) and parts[-2] in "tTwW":  # a symbol without a size has three fields
            addr, name = int(parts[0], 16) & ~1, parts[-1]
            size = int(parts[1], 16) if len(parts) == 4 else 0
            old = by_addr.get(addr)
            # Aliases (__muldi3 = __aeabi_lmul, __udivsi3 = __aeabi_uidiv): name the EABI one, keep the size.
            if old is None or (name.startswith("__aeabi") and not old[2].startswith("__aeabi")):
                by_addr[addr] = (addr, max(size, old[1] if old else 0), name)
            else:
                by_addr[addr] = (addr, max(size, old[1]), old[2])
    funcs = sorted(by_addr.values())
    return [f[0] for f in funcs], funcs


def _profile(build: pil.PilBuild, vectors: dict, reset: dict, work: Path, real: str) -> tuple[Counter, Counter, int]:
    """Instructions per function (and calls) over PROFILE_STEPS steps, from a single-step exec trace."""
    short = {k: v[:PROFILE_STEPS] for k, v in vectors.items()}
    stim = runner_io.encode_stimulus(**short, **reset, real=real, state=False)  # the recorded arrays carry the word
    log = work / f"exec-{build.target.name}-{real}.log"
    pil.run_image(build, stim, work_dir=work, extra_args=("-singlestep", "-d", "exec,nochain", "-D", str(log)))
    pcs = [int(m.group(1), 16) for m in re.finditer(r"Trace [^\[]*\[[0-9a-f]+/([0-9a-f]+)/", log.read_text())]
    log.unlink()
    starts, funcs = _functions(build.elf)
    insns, calls = Counter(), Counter()
    steps = 0
    i = 0
    while i < len(pcs):
        if pcs[i] != build.step_address:
            i += 1
            continue
        j = pcs.index(build.return_address, i)
        steps += 1
        prev = None
        for pc in pcs[i:j]:
            k = bisect.bisect_right(starts, pc) - 1
            name = funcs[k][2] if k >= 0 and pc < funcs[k][0] + max(funcs[k][1], 2) else "?"
            insns[name] += 1
            if pc == funcs[k][0] and prev != name:
                calls[name] += 1
            prev = name
        i = j
    return insns, calls, steps


def _helpers(build: pil.PilBuild) -> str:
    callees = [c for c in build.step_callees if c.startswith("__")]
    return ", ".join(callees) if callees else "-"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config", nargs="?", default=str(DEFAULT_CONFIG))
    ap.add_argument("--samples", type=int, default=2000, help="samples replayed per target (default 2000)")
    ap.add_argument("--no-profile", action="store_true", help="skip the Cortex-M0 trace of the fixed-point step")
    ns = ap.parse_args(sys.argv[1:] if argv is None else argv)
    cfg = load_config(ns.config)
    method = cfg.codegen.method
    prefix = cfg.codegen.prefix
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bench-fixed-") as tmp_name:
        tmp = Path(tmp_name)
        work = tmp / "pil"
        dirs = {nt: _render(cfg, method, nt, tmp) for nt in ("fixed", "float32")}
        rec = {nt: _record(cfg, method, nt, d, tmp / "cffi", ns.samples) for nt, d in dirs.items()}
        for nt, (run, vectors, _, _) in rec.items():
            print(f"{prefix} {nt}: SIL {SCENARIO} on the host, {run.n} samples, "
                  f"{'bit-exact' if run.bit_exact else 'MISMATCH'}; replaying {len(vectors['y'])} samples")
        rows = {}
        for target, nt in RUNS:
            _, vectors, reset, want = rec[nt]
            r = pil.run_pil_measured(dirs[nt], prefix, target, **vectors, **reset, real=nt, work_dir=work)
            msg = expected.first_mismatch(r.outputs, want, names=(target, "twin"))
            rows[target, nt] = (r, msg)
        target, nt, flags = PLAIN_PRODUCT
        _, vectors, reset, want = rec[nt]
        plain = pil.run_pil_measured(dirs[nt], prefix, target, **vectors, **reset, real=nt, work_dir=work,
                                     extra_flags=flags)
        plain_msg = expected.first_mismatch(plain.outputs, want, names=(target, "twin"))
        print()
        print(f"Instructions per step of {prefix} ({method}, {Path(ns.config).name}; arm-none-eabi-gcc "
              f"{' '.join(pbuild.PIL_OPT_FLAGS)}; qemu-system-arm TCG plugin: instructions, not cycles)")
        print()
        print("| target | FPU | variant | result | mean | max | text [B] | rodata [B] | step stack [B] own / measured "
              "| helpers called by the step |")
        print("| --- | --- | --- | --- | ---: | ---: | ---: | ---: | ---: | --- |")
        for (target, nt), (r, msg) in rows.items():
            b = r.build
            _, avg, hi = r.instruction_stats
            s = b.controller
            label = nt if nt == "fixed" else ("float32, soft float" if not b.target.hard_float else "float32, FPU")
            print(f"| {target} | {b.target.fpu} | {label} | {'bit-exact' if msg is None else 'MISMATCH'} | "
                  f"{avg:.1f} | {hi} | {s.text} | {s.rodata} | {b.step_stack} / {r.step_stack_measured} | "
                  f"{_helpers(b)} |")
        b, (_, avg, hi), s = plain.build, plain.instruction_stats, plain.build.controller
        print(f"| {PLAIN_PRODUCT[0]} | {b.target.fpu} | fixed, plain product ({' '.join(PLAIN_PRODUCT[2])}) | "
              f"{'bit-exact' if plain_msg is None else 'MISMATCH'} | {avg:.1f} | {hi} | {s.text} | {s.rodata} | "
              f"{b.step_stack} / {plain.step_stack_measured} | {_helpers(b)} |")
        print()

        def mean(t, nt):
            return rows[t, nt][0].instruction_stats[1]

        def peak(t, nt):
            return rows[t, nt][0].instruction_stats[2]

        print(f"cortex-m0 fixed: Thumb-1 product helper / plain product = "
              f"{mean('cortex-m0', 'fixed') / plain.instruction_stats[1]:.2f} (mean), "
              f"{peak('cortex-m0', 'fixed') / plain.instruction_stats[2]:.2f} (max)")
        for t in ("cortex-m0", "cortex-m3"):
            print(f"{t}: float32 soft / fixed = {mean(t, 'float32') / mean(t, 'fixed'):.2f} (mean), "
                  f"{peak(t, 'float32') / peak(t, 'fixed'):.2f} (max)")
        print(f"cortex-m0 fixed / cortex-m4f float32 = {mean('cortex-m0', 'fixed') / mean('cortex-m4f', 'float32'):.2f}"
              f" (mean); issue target on the M0: float32 soft / fixed >= 10 "
              f"({'met' if mean('cortex-m0', 'float32') >= 10 * mean('cortex-m0', 'fixed') else 'missed'})")
        for (target, nt), (_, msg) in [*rows.items(), ((PLAIN_PRODUCT[0], "fixed, plain product"), (None, plain_msg))]:
            if msg is not None:
                print(f"{target} {nt}: {msg}")
        if not ns.no_profile:
            b = rows["cortex-m0", "fixed"][0].build
            _, vectors, reset, _ = rec["fixed"]
            insns, calls, steps = _profile(b, vectors, reset, work, "fixed")
            total = sum(insns.values())
            print()
            print(f"Where the fixed-point step's instructions go on the cortex-m0 (single-step trace of the first "
                  f"{steps} steps, {total / max(steps, 1):.1f} instructions per step):")
            print()
            print("| function | instructions per step | share | calls per step | instructions per call |")
            print("| --- | ---: | ---: | ---: | ---: |")
            for name, n in insns.most_common():
                c = calls.get(name, 0) if name != f"{prefix}_step" else steps
                per_call = f"{n / c:.1f}" if c else "-"
                print(f"| {name} | {n / steps:.1f} | {100.0 * n / total:.1f} % | {c / steps:.1f} | {per_call} |")
    print(f"\n({time.perf_counter() - t_start:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
