"""What the HTML report is made from: the verify run's JSON, the C folder, the config's design, checked to belong together."""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass
from pathlib import Path

from codegen import __version__
from codegen.base.config import Config
from codegen.base.errors import CodegenError
from codegen.design.gpc import DelayDesign
from codegen.design.methods import design_method
from codegen.emit.build import RECORD_NAME, variant_context
from verify.static.proof import HARNESS_NAME, harness_text, read_variant

__all__ = ["ReportError", "VariantEvidence", "ReportInputs", "load_inputs", "read_verify_json"]

_DIGEST = re.compile(r"design sha256:([0-9a-f]{64})")


class ReportError(CodegenError):
    """The report's inputs are missing, unreadable or do not belong to one build."""


@dataclass(frozen=True)
class VariantEvidence:
    """One variant: its verify results, its render context, its design rows and its C files."""

    prefix: str
    method: str
    numeric_type: str
    verify: dict                    # the variant's entry of verify_report.json
    ctx: dict                       # codegen.emit.build.variant_context: the values as the C stores them
    rows: tuple[DelayDesign, ...]   # the design entry of each table row
    files: dict[str, str]           # {"h"|"c"|"tables_h"|"tables_c": file name}
    texts: dict[str, str]           # {file name: text} of the variant's C files (and the proof harness)
    harness: str | None             # the proof harness's file name in ``texts``, when the proof ran


@dataclass(frozen=True)
class ReportInputs:
    """Everything one report shows."""

    config_name: str
    config_sha256: str
    c_dir_name: str
    verify: dict
    record: str | None              # MISRA_DEVIATIONS.md of the C folder
    variants: tuple[VariantEvidence, ...]
    tool: str = f"codegen {__version__}"


def read_verify_json(path: Path | str) -> dict:
    """verify_report.json as a dict; ReportError naming the file when it cannot be read or is not one."""
    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ReportError(f"{p}: not found (run `codegen verify` first, or give --verify DIR)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ReportError(f"{p}: not a readable verify report ({type(exc).__name__}: {exc})") from None
    if not isinstance(data, dict) or not isinstance(data.get("variants"), list) or "ok" not in data:
        raise ReportError(f"{p}: not a verify report (no 'variants' list and 'ok' verdict)")
    return data


def _read(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ReportError(f"{path}: not found (the verify report names a variant whose C is not in the folder)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ReportError(f"{path}: cannot be read ({exc})") from None


def _variant(cfg: Config, c_dir: Path, entry: dict, proved: bool) -> VariantEvidence:
    try:
        prefix, method, nt = entry["prefix"], entry["method"], entry["numeric_type"]
    except (KeyError, TypeError):
        raise ReportError("verify report: a variant without prefix, method and numeric_type") from None
    ctx = variant_context(cfg, method, prefix, numeric_type=nt)
    files = dict(ctx["files"])
    texts = {name: _read(c_dir / name) for name in files.values()}
    digests = {name: m.group(1) for name in files.values() if (m := _DIGEST.search(texts[name]))}
    claimed = (entry.get("provenance") or {}).get("sha256")
    for name, digest in sorted(digests.items()):
        if digest != ctx["sha256"]:
            raise ReportError(f"{c_dir / name}: generated from design sha256:{digest[:16]}…, but {cfg.source} "
                              f"designs sha256:{ctx['sha256'][:16]}… (rebuild, or give the config it came from)")
    if claimed is not None and claimed != ctx["sha256"]:
        raise ReportError(f"verify report: variant {prefix} was verified against design sha256:{claimed[:16]}…, "
                          f"the C in {c_dir} is sha256:{ctx['sha256'][:16]}… (verify again)")
    harness = None
    if proved:
        harness = f"{prefix}_{HARNESS_NAME}"
        texts[harness] = harness_text(read_variant(c_dir, prefix))
    rows = design_method(cfg, method, check=True, analyse=True).rows
    return VariantEvidence(prefix, method, nt, entry, ctx, tuple(rows), files, texts, harness)


def load_inputs(cfg: Config, c_dir: Path | str, verify: dict) -> ReportInputs:
    """Gather and cross-check the report's inputs.

    Raises
    ------
    ReportError
        When the C folder lacks a verified variant's files, or the C, the
        config and the verify run are of different designs.
    """
    c_dir = Path(c_dir)
    if not c_dir.is_dir():
        raise ReportError(f"{c_dir}: not a folder of generated C")
    if not verify["variants"]:
        raise ReportError("verify report: no variant was verified")
    proved = {p.get("prefix") for p in (verify.get("assurance") or {}).get("proofs", [])}
    variants = tuple(_variant(cfg, c_dir, e, e.get("prefix") in proved) for e in verify["variants"])
    record = c_dir / RECORD_NAME
    source = Path(cfg.source) if cfg.source else None
    cfg_bytes = source.read_bytes() if source is not None and source.is_file() else b""
    return ReportInputs(config_name=source.name if source else "(config)",
                        config_sha256=hashlib.sha256(cfg_bytes).hexdigest(), c_dir_name=c_dir.name,
                        verify=verify, record=record.read_text(encoding="utf-8") if record.is_file() else None,
                        variants=variants)
