"""Golden output vectors of the committed C: recorded inputs and the exact outputs, replayed and compared bit for bit.

One CSV per config and prefix, ``verify/golden/<config stem>__<prefix>.csv``,
written by ``codegen verify --update-golden`` from a run that was bit-exact
against the twin. Each row holds the controller's inputs (y and r as the
raw bits of the C's real type, τ, new) and its outputs (u as raw bits,
delay, row, status); every scenario block starts from ``<prefix>_init``.
``codegen verify`` replays the inputs through the C in the folder and
compares the outputs exactly, so any change of behaviour of the generated
C — intended or not — shows as a failed check here and as a diff of the
committed file after ``--update-golden``.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from verify.binding.twin import REAL, UINT, CBinding, CVariant, VerifyError
from codegen.base.resources import package_path

__all__ = ["GOLDEN_DIR", "GOLDEN_SLICES", "GoldenResult", "golden_path", "golden_text", "read_golden",
           "compare_golden"]

GOLDEN_DIR = package_path("verify", "golden")
# Scenario -> samples kept from its start: setpoint steps, both saturation
# limits, and every injected fault (NaN, inf, huge values, delay stamps).
GOLDEN_SLICES = {"step_up": 400, "saturation": 1300, "faults": 2500}
_COLUMNS = "scenario,k,y,tau,new,r,u,delay,row,status"


def golden_path(config_source: str | Path, prefix: str, golden_dir: Path | str = GOLDEN_DIR,
                numeric_type: str = "float32") -> Path:
    """The golden file of a variant; a fixed-point one has its own (a prefix may exist in both)."""
    tail = "__fixed" if numeric_type == "fixed" else ""
    return Path(golden_dir) / f"{Path(config_source).stem}__{prefix}{tail}.csv"


def _types(nt: str, size: int = 4):
    """(value dtype, raw-bits dtype) of a numeric type; fixed point by its word size in bytes."""
    if nt == "fixed":
        return (np.int16, np.uint16) if size == 2 else (np.int32, np.uint32)
    return REAL[nt], UINT[nt]


def _hex(bits: np.ndarray, width: int) -> list[str]:
    return [f"0x{int(v):0{width}x}" for v in bits.tolist()]


def golden_text(variant: CVariant, config_source: str | Path, runs: dict) -> str:
    """The CSV of the golden vectors from bit-exact SIL runs (``{scenario: SilRun}``)."""
    nt = variant.numeric_type
    any_run = next(iter(runs.values()), None)
    size = any_run.y_in.dtype.itemsize if any_run is not None else 4
    width = 2 * size if nt == "fixed" else 8 if nt == "float32" else 16
    out = io.StringIO()
    sha = variant.provenance["sha256"] if variant.provenance else "unknown"
    out.write(f"# golden vectors of {variant.prefix} ({variant.method}, {nt}) for {Path(config_source).name}\n")
    out.write(f"# numeric_type: {nt}\n# method: {variant.method}\n# design_sha256: {sha}\n")
    if nt == "fixed":
        out.write("# y, r, u: counts as two's complement bits; each scenario block starts from <prefix>_init.\n")
    else:
        out.write("# y, r, u: raw IEEE-754 bits; each scenario block starts from <prefix>_init.\n")
    out.write("# regenerate (only when the change of behaviour is intended): codegen verify --update-golden\n")
    out.write(_COLUMNS + "\n")
    for name, keep in GOLDEN_SLICES.items():
        run = runs.get(name)
        if run is None:
            continue
        m = min(keep, run.n)
        u_bits = _types(nt, size)[1]
        ys = _hex(run.y_in[:m].view(u_bits), width)
        rs = _hex(run.r_in[:m].view(u_bits), width)
        us = _hex(np.ascontiguousarray(run.outputs["u"][:m]).view(u_bits), width)
        o = run.outputs
        for k in range(m):
            out.write(f"{name},{k},{ys[k]},{int(run.tau[k])},{int(run.new[k])},{rs[k]},{us[k]},"
                      f"{int(o['delay'][k])},{int(o['row'][k])},{int(o['status'][k])}\n")
    return out.getvalue()


def read_golden(path: Path) -> tuple[dict[str, str], dict[str, dict[str, np.ndarray]]]:
    """(header fields, {scenario: column arrays}) of a golden CSV.

    Raises
    ------
    VerifyError
        When the file is malformed.
    """
    meta: dict[str, str] = {}
    blocks: dict[str, list[list[str]]] = {}
    try:
        text = path.read_text(encoding="ascii")
    except (OSError, UnicodeDecodeError) as exc:
        raise VerifyError(f"{path}: cannot read golden vectors: {exc}") from None
    header_seen = False
    for lineno, line in enumerate(text.splitlines(), start=1):
        if line.startswith("#"):
            key, sep, value = line[1:].partition(":")
            if sep and key.strip().isidentifier():
                meta[key.strip()] = value.strip()
            continue
        if not header_seen:
            if line.strip() != _COLUMNS:
                raise VerifyError(f"{path}: line {lineno}: expected the header {_COLUMNS!r}")
            header_seen = True
            continue
        cells = line.split(",")
        if len(cells) != 10:
            raise VerifyError(f"{path}: line {lineno}: expected 10 columns")
        blocks.setdefault(cells[0], []).append(cells[1:])
    if meta.get("numeric_type") not in (*REAL, "fixed"):
        raise VerifyError(f"{path}: no '# numeric_type: float32|float64|fixed' line")
    out = {}
    for name, rows in blocks.items():
        try:
            cols = list(zip(*rows))
            out[name] = {
                "k": np.array([int(v) for v in cols[0]]),
                "y": np.array([int(v, 16) for v in cols[1]], dtype=np.uint64),
                "tau": np.array([int(v) for v in cols[2]]),
                "new": np.array([v == "1" for v in cols[3]]),
                "r": np.array([int(v, 16) for v in cols[4]], dtype=np.uint64),
                "u": np.array([int(v, 16) for v in cols[5]], dtype=np.uint64),
                "delay": np.array([int(v) for v in cols[6]]),
                "row": np.array([int(v) for v in cols[7]]),
                "status": np.array([int(v) for v in cols[8]]),
            }
        except ValueError:
            raise VerifyError(f"{path}: scenario {name}: a malformed number") from None
        if not np.array_equal(out[name]["k"], np.arange(len(rows))):
            raise VerifyError(f"{path}: scenario {name}: samples are not 0, 1, 2, ...")
    return meta, out


@dataclass
class GoldenResult:
    """The replay of one golden file: samples compared, how many differ, and the first difference."""

    path: str
    samples: int
    differing: int
    first: str | None
    note: str = ""

    @property
    def ok(self) -> bool:
        # An empty file proves nothing.
        return self.samples > 0 and self.differing == 0 and not self.note

    def to_dict(self) -> dict:
        return {"path": self.path, "samples": self.samples, "differing": self.differing, "first": self.first,
                "note": self.note, "ok": self.ok}


def compare_golden(b: CBinding, variant: CVariant, path: Path) -> GoldenResult:
    """Replay the golden inputs through the C of ``b`` and compare every output exactly."""
    meta, blocks = read_golden(path)
    nt = variant.numeric_type
    if meta["numeric_type"] != nt:
        return GoldenResult(str(path), 0, 0, None, note=f"golden vectors are {meta['numeric_type']}, "
                                                          f"the C is {nt}")
    real, ubits = _types(nt, b.ffi.sizeof(f"{b.prefix}_real_t"))
    as_c = int if nt == "fixed" else float
    x, out, inst, step = b.x, b.out, b.inst, b.step_fn
    total = differing = 0
    first = None
    for name, col in blocks.items():
        y = col["y"].astype(ubits).view(real)
        r = col["r"].astype(ubits).view(real)
        b.init()
        got_u = np.empty(len(y), dtype=real)
        got = np.empty((len(y), 3), dtype=np.int64)
        for k in range(len(y)):
            x.y, x.tau, x.new_measurement, x.r = as_c(y[k]), int(col["tau"][k]), bool(col["new"][k]), as_c(r[k])
            step(inst, x, out)
            got_u[k] = out.u
            got[k] = (out.delay, out.row, out.status)
        want = np.stack([col["delay"], col["row"], col["status"]], axis=1)
        bad = (got_u.view(ubits) != col["u"].astype(ubits)) | np.any(got != want, axis=1)
        total += len(y)
        differing += int(np.count_nonzero(bad))
        if bad.any() and first is None:
            k = int(np.argmax(bad))
            w = 2 * np.dtype(ubits).itemsize
            first = (f"{name} sample {k}: C u=0x{int(got_u[k:k + 1].view(ubits)[0]):0{w}x} delay={got[k, 0]} "
                     f"row={got[k, 1]} status={got[k, 2]}; golden u=0x{int(col['u'][k]):0{w}x} "
                     f"delay={want[k, 0]} row={want[k, 1]} status={want[k, 2]}")
    return GoldenResult(str(path), total, differing, first)
