"""The checks of one variant off the host, in the parent: ARM under qemu-user, the Cortex-M4F figures, the object-code rules, the Cortex-M PIL and the structural coverage."""

from __future__ import annotations

import subprocess
from pathlib import Path

from codegen.base.config import Config

from verify.binding.cbuild import CBuildError
from verify.binding.twin import CVariant, VerifyError, make_twin
from verify.suite.model import one_line

__all__ = ["arm_check", "arm_tools", "chosen_targets", "compared_targets", "cortex_m4_figures", "object_rules",
           "pil_check", "reset_args", "structural_check", "target_branches"]

def arm_tools(mode: str, chosen: tuple[str, ...]) -> tuple[bool, str]:
    """(whether the ARMv7 replay runs, the report's ARMv7 line: what runs, or why it does not)."""
    if "armv7" not in chosen:
        return False, f"ARMv7: not run (--target {','.join(chosen)})"
    if mode == "off":
        return False, "ARMv7: not run (--arm off)"
    from verify.targets import arm

    try:
        arm.find_tool(arm.ARM_LINUX_CC)
        arm.find_tool(arm.QEMU_ARM)
    except arm.ToolNotFoundError as exc:
        if mode == "require":
            raise VerifyError(f"--arm require: {exc}") from None
        return False, f"ARMv7: not run: {exc}"
    return True, (f"ARMv7: {arm.ARM_LINUX_CC} {' '.join(arm.ARM_LINUX_FLAGS + arm.ARM_FPU_FLAGS)}, "
                  f"run under {arm.QEMU_ARM}")


def chosen_targets(targets: tuple[str, ...] | None) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(the Cortex-M PIL targets to run, every target chosen); None: all of them."""
    from verify.targets.pil import DEFAULT_TARGETS as _PIL_TARGETS

    chosen = tuple(targets) if targets is not None else ("armv7",) + tuple(_PIL_TARGETS)
    unknown = [t for t in chosen if t not in ("host", "armv7") + tuple(_PIL_TARGETS)]
    if unknown:
        raise VerifyError(f"--target: unknown target(s) {', '.join(unknown)} (known: host, armv7, "
                          f"{', '.join(_PIL_TARGETS)})")
    return tuple(t for t in _PIL_TARGETS if t in chosen), chosen


def arm_check(binary, fail: str, run, v: CVariant, u0: float, y0: float) -> tuple[str, bool]:
    from verify.targets import arm as armmod
    from verify.targets.expected import first_mismatch
    from verify.targets.runner_io import RunnerError, RunnerOutputs

    if binary is None:
        return fail, False
    try:
        got = armmod.run_vectors(binary, run.y_in, run.tau, run.new, run.r_in, u0=u0, y0=y0,
                                 real=v.numeric_type, state=True)
    except (RunnerError, CBuildError, ValueError) as exc:
        return f"runner failed: {one_line(exc)}", False
    # The recorded outputs and states are the twin's (packed from it each
    # sample, and equal to the host C's bytes at every sample of this run).
    want = RunnerOutputs(v.numeric_type, run.outputs["u"], run.outputs["delay"], run.outputs["row"],
                         run.outputs["status"], run.states)
    msg = first_mismatch(got, want, {"y": run.y_in, "tau": run.tau, "new": run.new, "r": run.r_in},
                         names=("ARM", "twin"))
    if msg is None:
        return f"{run.n} samples bit-exact (outputs and state)", True
    return msg, False


def reset_args(cfg: Config, v: CVariant) -> tuple:
    """The SIL loop's reset as the C takes it: the config's u0, y0, or their counts for a fixed-point variant."""
    u0, y0 = cfg.model.u0, cfg.model.y0
    if v.numeric_type != "fixed":
        return u0, y0
    from verify.binding.numeric import codec_of

    codec = codec_of(make_twin(cfg, v.method, "fixed"))
    return codec.u_arg(u0), codec.y_arg(y0)


def structural_check(c_dir: Path, v: CVariant, cfg: Config, runs: dict, seqs: list, build_root: Path, arm_mode: str):
    """Statements, branches (gcc, gcovr) and MC/DC (clang-19) of the C over every vector run (verify.coverage.structural).

    The instrumented runners are separate programs, so this runs in the parent. A missing tool skips it
    with ``--arm auto`` on a developer machine and fails under ``CI=true`` or ``--arm require``.
    """
    import os

    from verify.coverage import structural as st
    from verify.targets.arm import ToolNotFoundError

    u0, y0 = cfg.model.u0, cfg.model.y0
    if v.numeric_type == "fixed":  # the runner takes counts: the sensor model converts the directed vectors
        from verify.binding.numeric import codec_of

        codec = codec_of(make_twin(cfg, v.method, "fixed"))
        seqs = [(name, codec.u_arg(a), codec.y_arg(b), [(codec.signal(y), tau, new, codec.signal(r))
                                                          for y, tau, new, r in seq]) for name, a, b, seq in seqs]
        u0, y0 = codec.u_arg(u0), codec.y_arg(y0)
    vecs = [(name, u0, y0, r.y_in, r.tau, r.new, r.r_in) for name, r in runs.items()]
    vecs += [st.from_sequence(name, a, b, seq) for name, a, b, seq in seqs]
    try:
        rep = st.structural_coverage(c_dir, v.prefix, v.numeric_type, vecs, u0=u0, y0=y0,
                                     work_dir=Path(build_root).parent / "structural")
    except ToolNotFoundError as exc:
        if arm_mode == "require" or os.environ.get("CI") == "true":
            return None, f"failed: {one_line(exc)}"
        return None, f"skipped: {one_line(exc)}"
    except (CBuildError, ValueError, RuntimeError) as exc:
        return None, f"failed: {one_line(exc)}"
    return rep, f"{len(vecs)} vectors"


_PIL_SAMPLES = 3000  # per target: one scenario's recorded inputs (the broadest one that ran bit-exact)
_PIL_ORDER = ("prbs", "faults", "saturation", "loss_30", "step_up")


def pil_check(c_dir: Path, v: CVariant, cfg: Config, runs: dict, arm_mode: str, targets: tuple[str, ...] = ()):
    """The recorded inputs of one scenario on the four Cortex-M machines under qemu-system-arm (verify.targets.pil)."""
    if arm_mode == "off":
        return None, "not run (--arm off)"
    name = next((n for n in _PIL_ORDER if n in runs), next(iter(runs), None))
    if name is None:
        return None, "not run (no bit-exact scenario)"
    from verify.targets import pil
    from verify.targets.arm import ToolNotFoundError

    run = runs[name]
    k = min(_PIL_SAMPLES, run.n)
    vectors = {"y": run.y_in[:k], "tau": run.tau[:k], "new": run.new[:k], "r": run.r_in[:k]}
    ru0, ry0 = reset_args(cfg, v)
    try:
        rep = pil.pil_report(c_dir, v.prefix, v.numeric_type, targets or pil.DEFAULT_TARGETS, vectors=vectors,
                             twin=make_twin(cfg, v.method, v.numeric_type), u0=ru0, y0=ry0)
    except ToolNotFoundError as exc:
        import os

        if arm_mode == "auto" and os.environ.get("CI") != "true":
            return None, f"skipped: {one_line(exc)}"
        return None, f"failed: {one_line(exc)}"
    return rep, f"scenario {name}, {k} samples"


def object_rules(c_dir: Path, v: CVariant, arm_mode: str) -> tuple[list, list[str]]:
    """verify.coverage.objects on the host, and on the Cortex-M4F when ARM checks are on (required: must run)."""
    from verify.coverage import objects

    reports, notes = [], []
    for target in ("host", "cortex-m4f") + (("cortex-m0plus",) if v.numeric_type == "fixed" else ()):
        if target != "host" and arm_mode == "off":
            notes.append(f"{target}: not checked (--arm off)")
            continue
        try:
            reports.append(objects.check_objects(c_dir, v.prefix, target))
        except CBuildError as exc:
            missing = "not installed" in str(exc)
            if missing and target != "host" and arm_mode == "auto":
                notes.append(f"{target}: skipped: {one_line(exc)}")
            else:
                notes.append(f"failed: {target}: {one_line(exc)}")
    return reports, notes


def cortex_m4_figures(c_dir: Path, v: CVariant, arm_mode: str) -> tuple[dict | None, str]:
    if arm_mode == "off":
        return None, "not measured (--arm off)"
    from verify.targets.arm import ToolNotFoundError
    from verify.targets.cortex_m4 import cortex_m4_report
    from verify.targets.runner_io import RunnerError

    try:
        rep = cortex_m4_report(c_dir, v.prefix)
    except ToolNotFoundError as exc:
        return None, f"skipped: {exc}"
    except (CBuildError, RunnerError, ValueError) as exc:
        return None, f"failed: {one_line(exc)}"
    t = rep.total
    return {"compiler": rep.compiler, "flags": " ".join(rep.flags), "text": t.text, "rodata": t.rodata,
            "data": t.data, "bss": t.bss, "step_stack_bytes": rep.step_stack, "step_stack_kind": rep.step_stack_kind,
            "step_callees": list(rep.step_callees), "instance_bytes": rep.instance_bytes}, ""


def target_branches(c_dir: Path, v: CVariant):
    """The variant's target-only preprocessor branches and the targets compiling each (verify.targets.branches)."""
    from verify.targets.branches import branch_map

    from codegen.base.cnames import file_names

    try:
        bm = branch_map(c_dir, tuple(file_names(v.prefix)))
    except (OSError, RuntimeError, subprocess.SubprocessError) as exc:
        return None, f"failed: {one_line(exc)}"
    missing = "; ".join(f"{t}: {why}" for t, why in bm.unavailable.items())
    return bm, (f"not asked: {missing}" if missing else "")


def compared_targets(vr) -> tuple[str, ...]:
    """The targets on which the run compared the C's outputs with the twin (whatever the outcome)."""
    ran = []
    if any(s.ran for s in vr.scenarios):
        ran.append("host")
    if any(s.arm_ok is not None for s in vr.scenarios):
        ran.append("armv7")
    if vr.pil is not None:
        ran += [t.target for t in vr.pil.targets if t.error is None]
    return tuple(ran)
