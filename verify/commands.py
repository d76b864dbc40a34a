"""The verifier's subcommand of the `codegen` command line (`codegen verify`), added through the `codegen.commands` entry point."""

from __future__ import annotations

import sys
from pathlib import Path

from codegen.base.errors import CodegenError
from codegen.cli import EXIT_FAIL, EXIT_OK, load, warn

__all__ = ["cmd_verify", "cmd_report", "register"]


def cmd_verify(args) -> int:
    """`codegen verify`: the folder's C against the design, or an image's table (--elf/--hex)."""
    from codegen.base.limits import check_flag

    cfg = load(args)
    if args.log is not None:
        return _verify_log(args, cfg)
    if args.log_map is not None or args.log_c:
        raise CodegenError("--log-map and --log-c: only with --log FILE")
    if args.elf is not None or args.hex is not None:
        return _verify_image(args, cfg)
    if args.long < 0:
        raise CodegenError(f"--long: must be >= 0 samples (got {args.long})")
    check_flag("--long", args.long, "verify --long")
    check_flag("--batch", args.batch, "verify --batch")
    if args.batch < 0:
        raise CodegenError(f"--batch: must be >= 0 instances (got {args.batch})")
    from codegen.base.files import check_output

    check_output(args.out, folder=True)
    from verify.report import report_files, summary_table
    from verify.suite import VerifyOptions, verify_c_dir

    from codegen.base.files import write_files_atomic

    if args.long < 100_000:
        warn(f"--long {args.long}: the long run is shorter than the 100,000 samples the verification asks for")
    targets = None if args.target is None else tuple(t.strip() for t in args.target.split(",") if t.strip())
    if targets == ():
        raise CodegenError(f"--target: names no target (got {args.target!r})")
    import os

    # Under CI a branch of the C that no run exercised fails, as if --require-all-branches were given.
    require_branches = args.require_all_branches or os.environ.get("CI") == "true"
    options = VerifyOptions(arm=args.arm, long_n=args.long, update_golden=args.update_golden, targets=targets,
                            static=args.static == "on", traces=args.mdf, batch=args.batch,
                            require_all_branches=require_branches)
    rep = verify_c_dir(cfg, args.c_dir, options)
    if args.static == "off":
        rep.notes.append("static rules and proof not run (--static off)")
    sys.stdout.write(summary_table(rep))
    files = report_files(rep, args.out)
    html = None
    if args.html:
        import json

        from verify.html import html_report

        html = html_report(cfg, args.c_dir, json.loads(files[Path(args.out) / "verify_report.json"]))
    if args.mdf:
        from verify.sil.traces import sil_traces

        from codegen.base.mdf import mdf_bytes

        groups = [g for v in rep.variants for g in sil_traces(v.variant.prefix, v.traces, cfg.T,
                                                               cfg.model.y_unit, cfg.model.u_unit)]
        files[Path(args.out) / "traces.mf4"] = mdf_bytes(groups)
    write_files_atomic(files)
    print(f"wrote {', '.join(str(p) for p in files)}")
    if html is not None:
        from codegen.base.files import write_folder_atomic

        write_folder_atomic(Path(args.out) / "html", html)
        print(f"wrote {Path(args.out) / 'html' / 'index.html'} ({len(html)} files)")
    return EXIT_OK if rep.ok else EXIT_FAIL


def cmd_report(args) -> int:
    """`codegen report`: the HTML report of a build and its verify run (verify_report.json)."""
    from codegen.base.files import check_output, write_folder_atomic
    from verify.html import html_report, read_verify_json

    cfg = load(args)
    check_output(args.out, folder=True)
    data = read_verify_json(Path(args.verify) / "verify_report.json")
    files = html_report(cfg, args.c_dir, data, tuple(args.study))
    write_folder_atomic(args.out, files)
    print(f"wrote {Path(args.out) / 'index.html'} ({len(files)} files); verify verdict "
          f"{'PASS' if data['ok'] else 'FAIL'}")
    return EXIT_OK


def _verify_image(args, cfg) -> int:
    # Image mode: the table of a linked or flashed image against the design; no SIL run.
    from verify.regression.image import check_image, image_markdown

    from codegen.base.files import write_files_atomic

    address = None
    if args.table_address is not None:
        try:
            address = int(args.table_address, 0)
        except ValueError:
            raise CodegenError(f"--table-address: not an integer address (got {args.table_address!r})") from None
    if args.hex is not None:
        rep = check_image(cfg, args.hex, table_address=address, elf_for_address=args.elf)
    else:
        rep = check_image(cfg, args.elf)
    text = image_markdown(rep)
    sys.stdout.write(text)
    out = Path(args.out) / "image_report.md"
    write_files_atomic({out: text})
    print(f"wrote {out}")
    return EXIT_OK if rep.ok else EXIT_FAIL


def _verify_log(args, cfg) -> int:
    # Log mode: an ECU's recorded log against the twin (and with --log-c the C); no SIL run.
    from codegen.base.files import check_output, write_files_atomic
    from verify.replay.log import parse_log_map
    from verify.replay.report import log_report_files, summary_line
    from verify.replay.run import check_log

    mapping = parse_log_map(args.log_map)
    check_output(args.out, folder=True)
    chk = check_log(cfg, args.log, args.c_dir, mapping=mapping, with_c=args.log_c)
    files = log_report_files(chk, args.out)
    print(summary_line(chk))
    write_files_atomic(files)
    print(f"wrote {', '.join(str(p) for p in files)}")
    return EXIT_OK if chk.ok else EXIT_FAIL


def register(add) -> None:
    """Add `codegen verify` to the command line (``add`` as in :mod:`codegen.cli`)."""
    p = add("verify", cmd_verify, "verify the generated C bit for bit against the design in closed loop")
    p.add_argument("--c-dir", type=Path, default=Path("generated_c"), metavar="DIR",
                   help="folder of the generated C to verify (default: generated_c)")
    p.add_argument("--out", type=Path, default=Path("verify_report"), metavar="DIR",
                   help="report folder (default: verify_report)")
    p.add_argument("--arm", choices=("auto", "require", "off"), default="auto",
                   help="replay on ARM under qemu-arm: when installed (default), required, or not at all")
    p.add_argument("--long", type=int, default=100_000, metavar="N",
                   help="samples of the long run (default: 100000)")
    p.add_argument("--batch", type=int, default=0, metavar="M",
                   help="also run every scenario over M network seeds, M instances of the C per call against "
                        "the array twin (float variants; default 0: not run)")
    p.add_argument("--target", default=None, metavar="LIST",
                   help="where the C runs besides the host: comma-separated among armv7, cortex-m4f, cortex-m7, "
                        "cortex-m3, cortex-m0 (default: all; --arm says whether missing tools skip or fail)")
    p.add_argument("--require-all-branches", action="store_true",
                   help="fail when a target-only preprocessor branch of the C (e.g. the Thumb-1 product) is compiled "
                        "by none of the targets run (default: the verdict names it; on under CI=true)")
    p.add_argument("--update-golden", action="store_true",
                   help="rewrite verify/golden/ from this run when every check passes")
    p.add_argument("--mdf", action="store_true",
                   help="also write traces.mf4 (ASAM MDF 4.10): every SIL run's inputs, the C's outputs, the plant")
    p.add_argument("--static", choices=("on", "off"), default="on",
                   help="MISRA C:2012, clang-tidy, gcc -fanalyzer and the Frama-C proof of the folder (default: "
                        "on; off skips them for quick iterations)")
    p.add_argument("--elf", type=Path, default=None, metavar="FIRMWARE.elf",
                   help="image mode: compare the gain table in this linked image with the design, bit for bit "
                        "(no SIL run); with --hex, only the table's address is taken from it")
    p.add_argument("--hex", type=Path, default=None, metavar="FILE",
                   help="image mode: an Intel HEX or S-record file of the calibration area (as INCA/CANape write it)")
    p.add_argument("--table-address", default=None, metavar="ADDR",
                   help="where the table starts in --hex (default: the --elf symbol, else the file's lowest address)")
    p.add_argument("--log", type=Path, default=None, metavar="FILE",
                   help="log mode: check an ECU's recorded log (CSV or MDF4: y, r, tau, new_measurement, u, status) "
                        "bit for bit against the twin of the --c-dir variant; writes log_report.md and a figure "
                        "(no SIL run)")
    p.add_argument("--log-map", default=None, metavar="NAME=COLUMN,...",
                   help="log mode: the log's column or channel name for a log name, e.g. y=sensor,u=cmd")
    p.add_argument("--html", action="store_true",
                   help="also write the HTML report of the build and this run into OUT/html (see codegen report)")
    p.add_argument("--log-c", action="store_true",
                   help="log mode: also replay the log through the generated C (cffi)")
    p = add("report", cmd_report, "write the HTML report of a build and its verify run: summary, code interface, "
                                  "traceability, verification, assurance, design")
    p.add_argument("--c-dir", type=Path, default=Path("generated_c"), metavar="DIR",
                   help="folder of the generated C that was verified (default: generated_c)")
    p.add_argument("--verify", type=Path, default=Path("verify_report"), metavar="DIR",
                   help="folder of the verify run's verify_report.json (default: verify_report)")
    p.add_argument("--out", type=Path, default=Path("report_html"), metavar="DIR",
                   help="report folder (default: report_html)")
    p.add_argument("--study", type=Path, action="append", default=[], metavar="DIR",
                   help="also include the figures and summaries of a codegen compare or campaign folder (repeatable)")
