"""Benchmark: instructions per step of the fixed-point step against the float32 step, on Cortex-M0, M3, M4F and M7.

Run as ``python bench/bench_fixed.py [CONFIG] [--samples N] [--no-profile]``.
Prints figures; asserts nothing.

One run, one config (default ``configs/dq250.toml``, its method): the
fixed-point and the float32 variant are rendered into temporary folders
(:func:`codegen.emit.build.render_files`), each runs the closed loop of the
``prbs`` scenario on the host (the SIL loop, bit-exact with its twin), and
the recorded controller inputs of that run are replayed on the bare-metal
images of :mod:`verify.targets.pil` under ``qemu-system-arm``: the fixed point and
float32 through soft float on the Cortex-M0 and M3, float32 (and, for
reference, fixed point) on the Cortex-M4F and M7. The coverage's directed
vectors (:func:`verify.coverage.tables.directed_vectors`: every row, saturation,
missing frames, rejected inputs) are replayed too, for the worst case.
Instructions are counted per step by the PIL's TCG plugin (QEMU models no
cycles: instructions, not cycles); each replay is also compared bit for bit
with the twin.

Printed per (target, variant): mean/max instructions per step over the
``prbs`` replay, the worst over it and the directed vectors, the
controller's code size (text, rodata), the step's stack (own frame and the
measured high-water mark with callees) and the run-time helpers it calls;
then the ratios (the issue's target: float32 soft / fixed >= 10 on the M0),
and, unless ``--no-profile``, where the fixed-point step's instructions go on
the Cortex-M0: a single-step QEMU trace of the first steps, attributed to the
functions of the image and counted by mnemonic (the Thumb-1 multiply-subtract
is inline: its four ``muls`` give the products per step). One more M0 row
builds the fixed-point C with ``-U__thumb__``, which compiles out the Thumb-1
branch (``templates/gpc_fixed.c.j2``): the plain product, a call of libgcc's
``__aeabi_lmul`` per term.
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

import numpy as np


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
from verify.coverage.tables import directed_vectors  # noqa: E402

__all__ = ["main"]

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_CONFIG = ROOT / "configs" / "dq250.toml"
SCENARIO = "prbs"
RUNS = (("cortex-m0", "fixed"), ("cortex-m0", "float32"), ("cortex-m3", "fixed"), ("cortex-m3", "float32"),
        ("cortex-m4f", "float32"), ("cortex-m4f", "fixed"), ("cortex-m7", "float32"), ("cortex-m7", "fixed"))
# For comparison: the fixed-point C on the M0 with the product helper's Thumb-1 branch compiled out
# (-U__thumb__: the plain product in the accumulator type, i.e. a call of libgcc's __aeabi_lmul).
PLAIN_PRODUCT = ("cortex-m0", "fixed", ("-U__thumb__",))
PROFILE_STEPS = 200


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


def _directed(cfg, method: str, numeric_type: str, like: np.ndarray):
    """The coverage's directed vectors (every row, inputs over many decades, saturation, missing frames,
    non-finite or out-of-range inputs, tau beyond the table) that start from the operating point, one after
    the other: the longest paths of the step, for its worst case."""
    twin = make_twin(cfg, method, numeric_type)
    codec = codec_of(twin)
    seqs = [seq for _, u0, y0, seq in directed_vectors(twin, cfg.model.u0, cfg.model.y0, cfg.compare.step)
            if (u0, y0) == (cfg.model.u0, cfg.model.y0)]
    rows = [x for seq in seqs for x in seq]
    with np.errstate(over="ignore", invalid="ignore"):
        y = np.array(codec.signals([x[0] for x in rows]), dtype=like.dtype)
        r = np.array(codec.signals([x[3] for x in rows]), dtype=like.dtype)
    vectors = {"y": y, "tau": np.array([min(int(x[1]), 65535) for x in rows], dtype=np.uint16),
               "new": np.array([bool(x[2]) for x in rows]), "r": r}
    reset = {"u0": codec.u_arg(cfg.model.u0), "y0": codec.y_arg(cfg.model.y0)}
    want = expected.twin_outputs(make_twin(cfg, method, numeric_type), **vectors, **reset, state=True)
    return vectors, reset, want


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


def _mnemonics(elf: Path) -> dict[int, str]:
    """pc -> mnemonic of every instruction of the image (objdump)."""
    od = pbuild.find_tool(pbuild.BARE_OBJDUMP)
    out = subprocess.run([od, "-d", "--no-show-raw-insn", str(elf)], capture_output=True, text=True, check=True).stdout
    found = {}
    for m in re.finditer(r"^\s*([0-9a-f]+):\s+([a-z][a-z0-9.]*)", out, re.M):
        found[int(m.group(1), 16)] = m.group(2)
    return found


def _profile(build: pil.PilBuild, vectors: dict, reset: dict, work: Path,
             real: str) -> tuple[Counter, Counter, int, Counter]:
    """Instructions per function, calls, steps and instructions by mnemonic over PROFILE_STEPS steps, from a
    single-step exec trace."""
    short = {k: v[:PROFILE_STEPS] for k, v in vectors.items()}
    stim = runner_io.encode_stimulus(**short, **reset, real=real, state=False)  # the recorded arrays carry the word
    log = work / f"exec-{build.target.name}-{real}.log"
    pil.run_image(build, stim, work_dir=work, extra_args=("-singlestep", "-d", "exec,nochain", "-D", str(log)))
    pcs = [int(m.group(1), 16) for m in re.finditer(r"Trace [^\[]*\[[0-9a-f]+/([0-9a-f]+)/", log.read_text())]
    log.unlink()
    starts, funcs = _functions(build.elf)
    mnem = _mnemonics(build.elf)
    insns, calls = Counter(), Counter()
    by_mnemonic = Counter()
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
            by_mnemonic[mnem.get(pc, "?")] += 1
            if pc == funcs[k][0] and prev != name:
                calls[name] += 1
            prev = name
        i = j
    return insns, calls, steps, by_mnemonic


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
        worst = {}
        directed = {nt: _directed(cfg, method, nt, rec[nt][1]["y"]) for nt in dirs}
        for target, nt in RUNS:
            _, vectors, reset, want = rec[nt]
            r = pil.run_pil_measured(dirs[nt], prefix, target, **vectors, **reset, real=nt, work_dir=work)
            msg = expected.first_mismatch(r.outputs, want, names=(target, "twin"))
            dv, dreset, dwant = directed[nt]
            w = pil.run_pil_measured(dirs[nt], prefix, target, **dv, **dreset, real=nt, work_dir=work)
            wmsg = expected.first_mismatch(w.outputs, dwant, names=(target, "twin"))
            rows[target, nt] = (r, msg if msg is not None else wmsg)
            worst[target, nt] = w.instruction_stats[2]
        target, nt, flags = PLAIN_PRODUCT
        _, vectors, reset, want = rec[nt]
        plain = pil.run_pil_measured(dirs[nt], prefix, target, **vectors, **reset, real=nt, work_dir=work,
                                     extra_flags=flags)
        plain_msg = expected.first_mismatch(plain.outputs, want, names=(target, "twin"))
        print()
        print(f"Instructions per step of {prefix} ({method}, {Path(ns.config).name}; arm-none-eabi-gcc "
              f"{' '.join(pbuild.PIL_OPT_FLAGS)}; qemu-system-arm TCG plugin: instructions, not cycles)")
        print()
        n_directed = len(next(iter(directed.values()))[0]["y"])
        print(f"(mean, max: the {SCENARIO} replay; worst: the max over it and {n_directed} samples of the coverage's "
              "directed vectors, every row and path)")
        print()
        print("| target | FPU | variant | result | mean | max | worst | text [B] | rodata [B] | step stack [B] own / "
              "measured | helpers called by the step |")
        print("| --- | --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | --- |")
        for (target, nt), (r, msg) in rows.items():
            b = r.build
            _, avg, hi = r.instruction_stats
            s = b.controller
            label = nt if nt == "fixed" else ("float32, soft float" if not b.target.hard_float else "float32, FPU")
            print(f"| {target} | {b.target.fpu} | {label} | {'bit-exact' if msg is None else 'MISMATCH'} | "
                  f"{avg:.1f} | {hi} | {max(hi, worst[target, nt])} | {s.text} | {s.rodata} | {b.step_stack} / "
                  f"{r.step_stack_measured} | {_helpers(b)} |")
        b, (_, avg, hi), s = plain.build, plain.instruction_stats, plain.build.controller
        print(f"| {PLAIN_PRODUCT[0]} | {b.target.fpu} | fixed, plain product ({' '.join(PLAIN_PRODUCT[2])}) | "
              f"{'bit-exact' if plain_msg is None else 'MISMATCH'} | {avg:.1f} | {hi} | - | {s.text} | {s.rodata} | "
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
            insns, calls, steps, by_mnemonic = _profile(b, vectors, reset, work, "fixed")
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
            # The Thumb-1 multiply-subtract is one inline sequence of 19 instructions with four muls (the
            # product of the setpoint's term two more): the products' share, from the muls executed.
            products = by_mnemonic["muls"] / 4 / max(steps, 1)
            print()
            print("By instruction (per step): " + ", ".join(f"{m} {n / steps:.1f}" for m, n in
                                                          by_mnemonic.most_common(12)))
            print(f"Products per step {products:.1f} (muls / 4): about {19 * products:.0f} instructions in the "
                  f"19-instruction multiply-subtract sequences, {total / max(steps, 1) - 19 * products:.0f} "
                  "for the rest of the step")
    print(f"\n({time.perf_counter() - t_start:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
