"""The ``codegen`` command: a thin layer over the library, mapping domain errors to exit codes."""

from __future__ import annotations

import argparse
import math
import sys
import warnings
from importlib.metadata import entry_points
from pathlib import Path

from codegen import __version__
from codegen.base.config import DEFAULT_CONFIG, identified_path, load_config
from codegen.base.errors import CodegenError

__all__ = ["COMMAND_GROUP", "EXIT_FAIL", "EXIT_OK", "EXIT_USAGE", "flags_markdown", "load", "main", "warn"]

# Entry-point group through which a package adds subcommands: each entry is a function
# register(add), add(name, func, help) -> argparse parser, as the built-in commands use.
COMMAND_GROUP = "codegen.commands"

EXIT_OK, EXIT_FAIL, EXIT_USAGE = 0, 1, 2


_said: set[str] = set()  # warnings already given in this run


def warn(msg: str) -> None:
    """Say ``msg`` once per run, as one line on stderr."""
    if msg not in _said:
        _said.add(msg)
        print(f"codegen: warning: {msg}", file=sys.stderr)


def load(args, path=None):
    """The config of ``args.config`` (or ``path``), its notes said as warnings."""
    cfg = load_config(path or args.config)
    for msg in cfg.notes:
        warn(msg)
    return cfg


def cmd_init(args) -> int:
    from codegen.base.starter import init_project

    for path in init_project(args.folder):
        print(f"wrote {path}")
    print(f"next: codegen build{'' if Path(args.folder) == Path('.') else f' (in {args.folder})'}, then codegen verify")
    return EXIT_OK


def cmd_design(args) -> int:
    cfg = load(args)
    from codegen.design.design_json import build_design, design_to_json
    from codegen.base.files import check_output, write_text_atomic

    check_output(args.out, folder=False)
    from codegen.design.step_check import design_rise_warning

    design = build_design(cfg)
    slow = design_rise_warning(cfg)  # after the design succeeded: an unstable one is the error, alone
    if slow:
        warn(slow)
    write_text_atomic(args.out, design_to_json(design))
    worst = max(design.delays, key=lambda r: r.spectral_radius)
    print(f"wrote {args.out}: {len(design.delays)} delays d = {design.d_min}..{design.d_max}, "
          f"lambda = {design.lam:g}, worst spectral radius {worst.spectral_radius:.4f} at d = {worst.d}")
    return EXIT_OK


def cmd_simulate(args) -> int:
    cfg = load(args)
    from codegen.base.files import check_output, write_files_atomic
    from codegen.study.openloop import open_loop_files, run_open_loop
    from codegen.model.plant import PlantModel

    check_output(args.out, folder=True)
    if args.csv is not None and args.input not in (None, "csv"):
        raise CodegenError(f"--csv: given with --input {args.input}; a CSV input is --input csv")
    kind = "csv" if args.csv is not None else args.input  # --csv alone means the CSV input
    run = run_open_loop(cfg, input_kind=kind, csv_path=args.csv)
    files = open_loop_files(run, Path(args.out))
    write_files_atomic(files)
    print(run.summary())
    op = PlantModel(cfg.plant).operating_range()
    print(f"operating range: P_T <= P_R <= P_S for u in [{op.u_min:.4g}, {op.u_max:.4g}] V; "
          f"no valve equilibrium (chatter) for u in ({op.chatter_u[0]:.4g}, {op.chatter_u[1]:.4g}) V")
    for path in files:
        print(f"wrote {path}")
    return EXIT_OK


def _trim_arg(text: str | None) -> tuple[int, int | None] | None:
    """``FIRST:LAST`` (LAST may be empty: to the end) as integers."""
    if text is None:
        return None
    first, sep, last = text.partition(":")
    try:
        if not sep:
            raise ValueError
        return int(first or 0), (int(last) if last else None)
    except ValueError:
        raise CodegenError(f"--trim: must be FIRST:LAST sample indices, LAST may be empty (got {text!r})") from None


def _fraction_arg(flag: str, value: float) -> float:
    if not 0.0 < value < 1.0:
        raise CodegenError(f"{flag}: must be in (0, 1) (got {value!r})")
    return value


def _pair_arg(flag: str, text: str | None) -> tuple[float, float] | None:
    """``A,B`` as two finite floats."""
    if text is None:
        return None
    try:
        a, b = (float(x) for x in text.split(","))
        if not (math.isfinite(a) and math.isfinite(b)):
            raise ValueError
    except ValueError:
        raise CodegenError(f"{flag}: must be two finite numbers U0,Y0 (got {text!r})") from None
    return a, b


def cmd_identify(args) -> int:
    cfg = load(args)
    from codegen.base.files import write_text_atomic
    from codegen.design.identified import identified_config_text
    from codegen.model.identification import identify_from_config

    out = args.out or identified_path(args.config, cfg)
    if out.resolve() == Path(args.config).resolve():
        where = "--out" if args.out else f"{args.config}: compare.identified_config"
        print(f"codegen: error: {where}: identify would overwrite the config it reads ({out}); name another file",
              file=sys.stderr)
        return EXIT_USAGE
    if args.data:
        return _identify_data(args, cfg, out)
    from codegen.base.files import check_output

    check_output(out, folder=False)
    result = identify_from_config(cfg)
    print(result.report())
    write_text_atomic(out, identified_config_text(cfg, result))
    print(f"wrote {out}")
    return EXIT_OK


def _identify_data(args, cfg, out: Path) -> int:
    """identify --data: the recording's identification, one library call."""
    from codegen.model.data_ident import DataIdentOptions
    from codegen.study.identify_report import run_identify_data

    if len(args.data) > 2:
        raise CodegenError(f"--data: given {len(args.data)} times; one file (split) or two (estimation, validation)")
    if args.op_window < 1:
        raise CodegenError(f"--op-window: must be >= 1 (got {args.op_window})")
    names = cfg.ident_data
    ident = cfg.identification
    opts = DataIdentOptions(
        data=tuple(str(p) for p in args.data),
        names=(args.t_channel or names.t, args.u_channel or names.u, args.y_channel or names.y),
        split=names.split if args.split is None else _fraction_arg("--split", args.split), op_window=args.op_window, detrend=args.detrend,
        search=not args.no_search, orders=(ident.na, ident.nb, ident.nk), trim=_trim_arg(args.trim),
        operating_point=_pair_arg("--op", args.op), resample=args.resample)
    summary, warnings_ = run_identify_data(cfg, opts, out, args.report)
    for w in warnings_:
        warn(w)
    print(summary)
    return EXIT_OK


class _Progress:
    """A tqdm bar on a terminal only (disable=None), never in logs or pipes; created on the first report."""

    def __init__(self, desc: str):
        self.desc, self.bar = desc, None

    def __call__(self, done: int, total: int) -> None:
        if self.bar is None:
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=self.desc, unit="batch", file=sys.stderr, disable=None, leave=False)
        self.bar.update(done - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def cmd_campaign(args) -> int:
    # The spec names the base config (plant, [requirements], scenarios; --config when it names none)
    # and the design (controllers); see codegen.study.campaign.spec.
    from codegen.study.campaign.executors import check_options
    from codegen.study.campaign.spec import load_spec

    spec = load_spec(args.spec, default_config=args.config)  # before any design: a bad spec fails fast
    check_options(args.executor, args.workers, args.scheduler)
    from codegen.study.campaign.plan import make_plan
    from codegen.study.campaign.run import check_out_dir
    from codegen.base.files import write_folder_atomic

    out = check_out_dir(args.out)
    plan = make_plan(spec)
    if args.replay is not None:
        from codegen.study.campaign.replay import replay, replay_files, replay_folder

        rep = replay(plan, args.replay, out)
        folder = out / "replay" / replay_folder(args.replay)
        write_folder_atomic(folder, replay_files(rep, plan))
        print(f"replayed {rep.run_id}: {rep.recorded} to the recorded row; wrote {folder}")
        return EXIT_FAIL if rep.recorded.startswith("differs") else EXIT_OK
    from codegen.study.campaign.executors import open_executor
    from codegen.study.campaign.report import report_files, summary_lines
    from codegen.study.campaign.results import load_rows
    from codegen.study.campaign.run import run_campaign

    bar = _Progress("campaign")
    try:
        with open_executor(args.executor, args.workers, args.scheduler) as ex:
            run = run_campaign(plan, out, ex, resume=args.resume, progress=bar)
    finally:
        bar.close()
    rows = load_rows(plan, out)
    files = report_files(plan, rows)
    write_folder_atomic(out, files)
    print(f"{spec.rows:,} closed-loop runs in {plan.n_chunks} chunks on {ex.description}: {run.ran} run, "
          f"{run.kept} kept, {run.wall_s:.1f} s")
    for line in summary_lines(plan, rows):
        print(line)
    print(f"wrote {', '.join(sorted(files))} and {plan.n_chunks} chunk files to {args.out}")
    return EXIT_OK


def cmd_tune(args) -> int:
    # Like compare: --config brings [requirements], [compare], [compare.spread]
    # and [tune]; the identified config the model the candidates are built from.
    cfg = load(args)
    from codegen.base.files import write_text_atomic
    from codegen.study.campaign.requirements import summary_line, verdict_markdown
    from codegen.study.tune import tune, tuned_config_text
    from codegen.study.campaign.validation import check_validation

    ident = args.identified or identified_path(args.config, cfg)
    design = load(args, ident)
    check_validation(cfg, design)
    out = args.out or ident
    from codegen.base.files import check_output

    check_output(out, folder=False)
    bars: dict[str, _Progress] = {}

    def progress(stage: str, done: int, total: int) -> None:
        bar = bars.setdefault(stage, _Progress(f"tune: {stage}"))
        bar.__call__(done, total)

    try:
        res = tune(cfg, design, progress=progress)
    finally:
        for bar in bars.values():
            bar.close()
    b = res.best
    print(f"tuned: buffered method, {b.candidate.text()}")
    print(f"{len(res.screened)} candidates screened, {len(res.finals)} judged on the full validation and spread")
    sys.stdout.write(verdict_markdown(res.report))
    print(summary_line(res.report))
    write_text_atomic(out, tuned_config_text(res, cfg, design))
    print(f"wrote {out}")
    return EXIT_OK


def cmd_compare(args) -> int:
    # The [requirements], [compare] and [compare.spread] of --config apply; the identified config
    # brings the controllers (codegen.study.compare_run decides what runs).
    cfg = load(args)
    from codegen.base.files import check_output, write_files_atomic
    from codegen.study.compare import check_options
    from codegen.study.compare_run import find_identified, run_compare

    runs, scenario = check_options(cfg, args.runs, args.scenario)
    check_output(args.out, folder=True)
    ident, identified = find_identified(cfg, args.config, args.identified)
    for msg in identified.notes if identified is not None else ():
        warn(msg)
    bars: dict[str, _Progress] = {}

    def progress(stage: str, done: int, total: int) -> None:
        bars.setdefault(stage, _Progress(stage))(done, total)

    try:
        res = run_compare(cfg, identified, ident, args.out, runs=runs, scenario=scenario, require=args.require,
                          mdf=args.mdf, progress=progress)
    finally:
        for bar in bars.values():
            bar.close()
    for msg in res.warnings:
        warn(msg)
    write_files_atomic(res.files)
    print(res.summary)
    if res.verdict is not None:
        print()
        sys.stdout.write(res.verdict)
    print(f"wrote {len(res.files)} files to {args.out}")
    if res.failure:
        print(f"codegen: requirement not met: {res.failure}", file=sys.stderr)
        return EXIT_FAIL
    for msg in res.unchecked:
        warn(msg)
    return EXIT_OK


def cmd_can_bound(args) -> int:
    cfg = load(args)
    from codegen.network.can_bounds import config_bounds_text

    sys.stdout.write(config_bounds_text(cfg))
    return EXIT_OK


def cmd_can_c(args) -> int:
    # The message set and the loop's roles are can-bound's ([can] of --config, else the default);
    # the config's units and actuator limits are what the signals must carry.
    cfg = load(args)
    from codegen.network.can_frames import DEFAULT_DBC, check_can_c, can_spec_of_config, load_loop_frames, write_can_c

    spec = can_spec_of_config(cfg)
    dbc = args.dbc or spec.dbc or DEFAULT_DBC
    load_loop_frames(dbc, spec, y_unit=cfg.model.y_unit, u_unit=cfg.model.u_unit,
                     u_range=(cfg.actuator.u_min, cfg.actuator.u_max))
    if args.check:
        diff = check_can_c(dbc, args.out, spec)
        if diff:
            sys.stdout.write(diff)
            print(f"codegen: {args.out} differs from what {dbc} generates; run `codegen can-c` and commit the result",
                  file=sys.stderr)
            return EXIT_FAIL
        print(f"{args.out} is up to date")
        return EXIT_OK
    for path in write_can_c(dbc, args.out, spec):
        print(f"wrote {path}")
    return EXIT_OK


def cmd_build(args) -> int:
    cfg = load(args)  # before the heavy imports: a bad config fails fast
    if args.numeric_type is not None:
        import dataclasses

        cfg = dataclasses.replace(cfg, codegen=dataclasses.replace(cfg.codegen, numeric_type=args.numeric_type))
    from codegen.emit.build import build, check
    from codegen.base.files import check_output

    if args.check:
        if not Path(args.out).is_dir():
            raise CodegenError(f"{args.out}: no such folder to check; run `codegen build --out {args.out}` first")
        diff = check(cfg, args.out, all_variants=args.all)
        if diff:
            sys.stdout.write(diff)
            print(f"codegen: {args.out} differs from what {args.config} generates; "
                  f"run `codegen build` and commit the result", file=sys.stderr)
            return EXIT_FAIL
        print(f"{args.out} is up to date")
        return EXIT_OK
    check_output(args.out, folder=True)
    res = build(cfg, args.out, all_variants=args.all)
    for msg in res.warnings:
        warn(msg)
    for path in res.paths:
        print(f"wrote {path}")
    for line in res.fixed_derivation:
        print(f"fixed point {line}")
    return EXIT_OK


def cmd_a2l(args) -> int:
    cfg = load(args)  # before the heavy imports: a bad config fails fast
    from codegen.emit.a2l import a2l_file, default_out
    from codegen.base.files import write_text_atomic

    out = args.out or default_out(cfg)
    res = a2l_file(cfg, args.elf, instance=args.instance, outputs=args.outputs, name=Path(out).name)
    write_text_atomic(out, res.text)
    for note in res.notes:
        warn(note)
    where = ("placeholder addresses (0)" if res.placeholder
             else f"addresses from {args.elf} ({res.byte_order}-endian), table at 0x{res.table_address:08x}")
    print(f"wrote {out}: {res.characteristics} characteristics, {res.measurements} measurements "
          f"(instance {res.instance}{f', outputs {res.outputs}' if res.outputs else ''}); {where}")
    return EXIT_OK


def cmd_fmu(args) -> int:
    cfg = load(args)  # before the heavy imports: a bad config fails fast
    from codegen.emit.fmu.build import build_fmu, default_out

    res = build_fmu(cfg, args.out or default_out(cfg), fmi=args.fmi, numeric_type=args.numeric_type,
                    binary=not args.no_binary)
    md = res.interface
    what = f"sources and {res.binary}" if res.binary else "sources only (no binary)"
    print(f"wrote {res.path}: FMI {md.fmi}.0 co-simulation, {md.model_identifier} ({md.method}, {md.numeric_type}), "
          f"T = {md.T!r} s, design sha256:{md.sha256[:12]}; {what}; {res.size:,} bytes")
    return EXIT_OK


class _Parser(argparse.ArgumentParser):
    """argparse with the tool's one-line error (no usage block), exit status 2."""

    def error(self, message: str):  # type: ignore[override]
        print(f"codegen: error: {self.prog}: {' '.join(message.split())} (see {self.prog} --help)", file=sys.stderr)
        sys.exit(EXIT_USAGE)


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="codegen",
        description="Design, generate and verify the networked GPC of an electro-hydraulic wet clutch.",
    )
    parser.add_argument("--version", action="version", version=f"codegen {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)

    def add(name: str, func, help_text: str) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.add_argument("--config", type=Path, default=None,
                       help=f"design configuration (default: {DEFAULT_CONFIG}; `codegen init` writes one)")
        p.set_defaults(func=func)
        return p

    p = sub.add_parser("init", help="write a starter project (the shipped configs, the DBC, a README stub) into a folder",
                       description="write a starter project (the shipped configs, the DBC, a README stub) into a folder")
    p.add_argument("folder", nargs="?", type=Path, default=Path("."), metavar="DIR",
                   help="folder of the new project (default: the current folder); nothing in it is replaced")
    p.set_defaults(func=cmd_init)

    _add_design_commands(add)
    _add_study_commands(add)
    _add_code_commands(add)

    # Commands of other installed packages (the verifier's `verify`): the library never imports them.
    for entry in sorted(entry_points(group=COMMAND_GROUP), key=lambda e: e.name):
        entry.load()(add)
    return parser


def _add_design_commands(add) -> None:
    """design, simulate, identify: the model and the design."""
    p = add("design", cmd_design, "design the GPC for every delay and write design.json")
    p.add_argument("--out", type=Path, default=Path("design.json"), metavar="FILE", help="output file (default: design.json)")

    p = add("simulate", cmd_simulate, "run an open-loop experiment on the valve-clutch simulator")
    p.add_argument("--out", type=Path, default=Path("simulate_out"), metavar="DIR", help="output folder (default: simulate_out)")
    p.add_argument("--input", choices=("step", "prbs", "csv"), default=None,
                   help="override simulate.input of the config")
    p.add_argument("--csv", type=Path, default=None, metavar="FILE",
                   help="CSV of t and voltage or current (see simulate.csv_signal)")

    p = add("identify", cmd_identify, "identify an ARX model from a PRBS run and write a design config")
    p.add_argument("--out", type=Path, default=None, metavar="FILE",
                   help="config to write (default: compare.identified_config of --config, relative to its "
                        "folder, else <config>_identified.toml beside it)")
    p.add_argument("--data", type=Path, action="append", default=None, metavar="FILE",
                   help="identify from a bench recording (CSV with a header row, or MDF4) instead of the simulator; "
                        "twice: the first for estimation, the second for validation")
    for sig, what in (("t", "time (MDF: default the master)"), ("u", "input, V"), ("y", "output, m")):
        p.add_argument(f"--{sig}-channel", default=None, metavar="NAME",
                       help=f"column or channel of the {what} (default: identification.data.{sig}, else {sig})")
    p.add_argument("--op-window", type=int, default=100, metavar="N",
                   help="with --data: the operating point is the mean of the first N samples of each file (default: 100)")
    p.add_argument("--detrend", action="store_true", help="with --data: remove a least-squares line from y")
    p.add_argument("--resample", choices=("zoh", "linear"), default=None,
                   help="with --data: put a recording made at another rate on the grid of [sampling] T, by "
                        "zero-order hold or linear interpolation (no anti-alias filter; default: such a file is refused)")
    p.add_argument("--trim", default=None, metavar="FIRST:LAST",
                   help="with --data: keep samples FIRST..LAST-1 of each file (LAST empty: to the end), before "
                        "anything else")
    p.add_argument("--op", default=None, metavar="U0,Y0",
                   help="with --data: the operating point (V, m) instead of the mean of the first --op-window "
                        "samples (then no samples are set aside)")
    p.add_argument("--split", type=float, default=None, metavar="F",
                   help="with one --data file: the fraction used for estimation, the first part (default: "
                        "identification.data.split, else 0.5)")
    p.add_argument("--no-search", action="store_true",
                   help="with --data: fit the orders of [identification] only (default: search na, nb 1..4, nk 1..3)")
    p.add_argument("--report", type=Path, default=Path("identify_report"), metavar="DIR",
                   help="with --data: the report folder (default: identify_report)")


def _add_study_commands(add) -> None:
    """compare, campaign, tune: the closed loops on the simulator."""
    p = add("compare", cmd_compare, "compare the controllers in closed loop over the network (Figs 6-8)")
    p.add_argument("--runs", default=None, metavar="N", help="Monte Carlo runs (network seeds); default: compare.runs")
    p.add_argument("--out", type=Path, default=Path("compare_out"), metavar="DIR", help="output folder (default: compare_out)")
    p.add_argument("--scenario", default=None, metavar="NAME", help="step, ramp or sequence; default: compare.scenario")
    p.add_argument("--identified", type=Path, default=None, metavar="FILE",
                   help="identified design for the physical simulator (default: compare.identified_config, "
                        "else <config>_identified.toml)")
    p.add_argument("--mdf", action="store_true",
                   help="also write traces.mf4 (ASAM MDF 4.10): each case's example run per controller")
    p.add_argument("--require", action="store_true",
                   help="exit 1 when the configured controller misses a requirement of --config's "
                        "[requirements] (judged on the physical simulator, else on the ARX model)")

    p = add("campaign", cmd_campaign, "run a robustness campaign (parameter draws x network cases x design "
                                       "variants x scenarios) on the physical simulator, in chunks, locally or on Dask")
    p.add_argument("--spec", type=Path, required=True, metavar="FILE.toml", help="campaign spec (see docs/campaigns.md)")
    p.add_argument("--out", type=Path, default=Path("campaign_out"), metavar="DIR", help="output folder (default: campaign_out)")
    p.add_argument("--executor", choices=("local", "dask"), default="local",
                   help="local processes (default) or dask.distributed")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="Dask scheduler, e.g. tcp://host:8786 (default: start a LocalCluster)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local processes or LocalCluster workers (default: the cores available)")
    p.add_argument("--resume", action="store_true", help="keep the chunks already in --out; run the others")
    p.add_argument("--replay", default=None, metavar="RUN_ID",
                   help="rerun one run (variant/network/scenario/draw) with its signals and a figure")

    p = add("tune", cmd_tune, "search the buffered GPC's horizons, lambda, T-filter and buffer delay on the "
                               "physical simulator against the requirements; write the tuned config")
    p.add_argument("--identified", type=Path, default=None, metavar="FILE",
                   help="identified design the candidates start from (default: compare.identified_config, "
                        "else <config>_identified.toml)")
    p.add_argument("--out", type=Path, default=None, metavar="FILE",
                   help="tuned config to write (default: the identified config itself)")


def _add_code_commands(add) -> None:
    """can-bound, can-c, build, fmu, a2l: the network analysis and the generated files."""
    add("can-bound", cmd_can_bound, "print the CAN delay bounds (eq. 12 and RTA) and the d_M they imply")

    p = add("can-c", cmd_can_c, "generate the pack/unpack C of the loop's CAN frames from the DBC (cantools)")
    p.add_argument("--dbc", type=Path, default=None, metavar="FILE",
                   help="DBC file (default: can.dbc of --config, else configs/dq250.dbc)")
    p.add_argument("--out", type=Path, default=Path("examples/ecu_task/can"), metavar="DIR",
                   help="output folder (default: examples/ecu_task/can)")
    p.add_argument("--check", action="store_true",
                   help="write nothing; exit 1 with a unified diff when the output folder differs")

    p = add("build", cmd_build, "generate the controller C (header, step, gain tables) from the design")
    p.add_argument("--out", type=Path, default=Path("generated_c"), metavar="DIR", help="output folder (default: generated_c)")
    p.add_argument("--all", action="store_true",
                   help="emit every delay method side by side as <prefix>_gs, _avg, _id, _buf, and the "
                        "config's method in fixed point as <prefix>_fx")
    p.add_argument("--numeric-type", choices=("float32", "float64", "fixed"), default=None,
                   help="override codegen.numeric_type (e.g. --numeric-type fixed --out generated_c/fixed)")
    p.add_argument("--check", action="store_true",
                   help="write nothing; exit 1 with a unified diff when the output folder differs")

    p = add("fmu", cmd_fmu, "write the FMI co-simulation FMU of the controller: the generated C and its FMI glue as "
                             "sources, a binary for this machine, one doStep per sample T")
    p.add_argument("--out", type=Path, default=None, metavar="FILE.fmu", help="output file (default: <prefix>.fmu)")
    p.add_argument("--fmi", type=int, choices=(2, 3), default=2, help="FMI version: 2.0 (default) or 3.0")
    p.add_argument("--numeric-type", choices=("float32", "float64", "fixed"), default=None,
                   help="override codegen.numeric_type (fixed point keeps the FMU's interface in the config's units)")
    p.add_argument("--no-binary", action="store_true",
                   help="a source FMU only, without the binary for this machine (no compiler needed)")

    p = add("a2l", cmd_a2l, "write the ASAP2 (A2L) description of the controller for INCA/CANape: gain table, "
                             "instance state and outputs")
    p.add_argument("--elf", type=Path, default=None, metavar="FIRMWARE.elf",
                   help="linked image with DWARF (-g): addresses, sizes and byte order from it (default: "
                        "placeholder addresses 0, to fill in with a2ltool --update)")
    p.add_argument("--out", type=Path, default=None, metavar="FILE.a2l", help="output file (default: <prefix>.a2l)")
    p.add_argument("--instance", default=None, metavar="PATH",
                   help="C path of the controller instance, e.g. task.gpc (default: with --elf the one static "
                        "object of type <prefix>_instance_t, else task.gpc of examples/ecu_task)")
    p.add_argument("--outputs", default=None, metavar="PATH",
                   help="C path of the step's outputs, e.g. task.last; '' leaves them out (default: as --instance "
                        "for <prefix>_out_t, else task.last)")


def flags_markdown() -> str:
    """The flag reference of every command, as Markdown tables (docs/commands.md holds it, checked by a test).

    Taken from the parser itself, the verifier's commands included, so the reference cannot drift from
    ``--help``.
    """
    parser = _parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    out = []
    for name, cmd in sub.choices.items():
        rows = [_flag_row(a) for a in cmd._actions if not isinstance(a, argparse._HelpAction) and a.dest != "config"]
        out.append(f"### `codegen {name}` {{#{name}}}\n\n{cmd.description}\n")
        if rows:
            out.append("| flag | meaning |\n| --- | --- |\n" + "".join(f"| {f} | {h} |\n" for f, h in rows))
    return "\n".join(out)


def _flag_row(action: argparse.Action) -> tuple[str, str]:
    if action.choices:
        value = "|".join(str(c) for c in action.choices)
    elif action.metavar:
        value = action.metavar
    else:
        value = action.dest.upper()
    if not action.option_strings:  # a positional argument
        flag = f"`{value}`"
    elif action.nargs == 0:  # a switch
        flag = f"`{action.option_strings[0]}`"
    else:
        flag = f"`{action.option_strings[0]} {value}`"
    text = " ".join((action.help or "").split())
    return flag, text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``codegen`` console script; returns the exit status."""
    args = _parser().parse_args(argv)
    _said.clear()
    if hasattr(args, "config") and args.config is None:
        args.config = DEFAULT_CONFIG
        if not DEFAULT_CONFIG.exists() and args.command != "campaign":  # a campaign spec names its config
            print(f"codegen: error: {DEFAULT_CONFIG}: no such file here; run `codegen init` to write a starter "
                  f"project into this folder, or give --config FILE", file=sys.stderr)
            return EXIT_USAGE
    with warnings.catch_warnings():
        # Floating-point warnings of numpy: every result is checked for finiteness where it matters,
        # so they add nothing but lines. Any other warning is said in one line.
        warnings.simplefilter("ignore", RuntimeWarning)
        warnings.showwarning = _show_warning
        try:
            return args.func(args)
        except (CodegenError, OSError) as exc:
            # Domain errors (ConfigError, DesignError, ...) share CodegenError;
            # file and compiler errors are OSError. One line, no traceback; any
            # other exception is a bug and keeps its traceback.
            print(f"codegen: error: {_one_line(exc)}", file=sys.stderr)
            return EXIT_USAGE
        except MemoryError:
            print("codegen: error: out of memory; reduce the sizes (README, Limits)", file=sys.stderr)
            return EXIT_USAGE
        except ValueError as exc:
            # numpy.linalg.LinAlgError: a numerical solve on values the checks let through failed.
            if type(exc).__name__ != "LinAlgError":
                raise
            print(f"codegen: error: {args.config}: a linear solve failed ({_one_line(exc)}); the plant or model "
                  f"values are outside what the numerics can handle", file=sys.stderr)
            return EXIT_USAGE


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    warn(" ".join(str(message).split()))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
