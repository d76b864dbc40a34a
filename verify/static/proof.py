"""Frama-C proof of one generated variant: no run-time error and bounded, finite outputs and state for every input, every step.

:func:`prove` renders the harness ``harness.c.j2`` (beside this module) for a
variant of a C folder, with the names and dimensions read from its header,
next to a copy of the variant's files in a temporary folder, and runs
``frama-c`` on it:

1. **EVA** (abstract interpretation) over an unbounded loop of steps with any
   bit pattern of ``y`` and ``r``, any ``tau`` and flag, and a reset with any
   ``u0, y0`` between steps; every alarm it cannot exclude is a run-time error
   it could not rule out, and the harness's ACSL assertions (``u`` finite and
   within the table's limits, the row, every real field of the state finite)
   must come out valid;
2. **WP** (deductive proof), for a variant with a delay window: the window
   function's contract (``tau_sum`` is the sum of its ring, ``tau_pos < N``,
   ``tau_count <= N``) and, in a run of its own, every run-time-error
   assertion inside it (no wrap-around of the sum), by an SMT prover through
   Why3 (:data:`WINDOW_PROVERS`); then the loop invariant of the harness and
   the relation ``delay = D_ROW0 + row`` by Qed, WP's own simplifier, with a
   prover that knows floats (:data:`FLOAT_PROVERS`) where Qed alone does not
   conclude (tau as the age of the held frame). EVA takes the window function
   by that contract (``-eva-use-spec``): the sum is a relation between N + 1
   memory cells that its intervals cannot hold.
   For a variant with the buffered receiver, WP proves the ``loop assigns``
   of a step emitted with loops (EVA checks none of them).

The properties come from Frama-C's own consolidated report (``-report-csv``):
a property counts as proved only with the status ``Valid`` (proved, and so is
everything it was proved from); an unreachable one ("Dead") is not proved.
The result says which tool, version, flags and prover did it, every property
with its status, place and label, and EVA's alarm count.

Why the options (:data:`WARN_FLAGS`, :data:`EVA_FLAGS`, :func:`_main_flags`):

- ``-warn-special-float none``: NaN and infinities are values, not alarms
  (inputs may be anything; an overflowing sum is mapped to u_min); what must
  not happen is a NaN or infinity *staying* in the output or state, which
  the assertions say.
- ``-warn-unsigned-overflow``, ``-warn-unsigned-downcast``,
  ``-warn-signed-downcast``, ``-warn-invalid-pointer``: wrap-around is
  defined C but would break the window's arithmetic, so it is an alarm too.
- ``-inline-calls <is_finite>,<step>``: EVA learns nothing about a caller's
  variable from a test inside a callee, and WP reasons about the harness's
  local instance (separate from its inputs by construction) only when the step
  is in main; the inlined copies are the analysed code.
- ``-eva-domains equality``: relates the inlined test's copy of a value to
  the value itself, so that the test's NaN and range reduction reaches it.
- ``-eva-partition-history 3``: keeps the paths through each inlined test
  apart until its result is used.
- ``-eva-auto-loop-unroll`` (the longest array + 1): the initialising loops
  and the receiver's search unrolled, every array cell written known as such.
- ``-from-verify-assigns``: the harness's ``assigns`` clauses (which WP relies
  on) checked against what EVA saw written.

The buffered receiver stores y only when it is finite, a relation between a
flag and y; the harness gives y as three classes EVA keeps apart (a
``split``): every finite value, -inf or NaN, +inf.

**Fixed point** (``numeric_type`` "fixed"): the same harness and runs, with
integer claims. y and r are every value of the word (the stated ranges'
outside included) and the properties are ranges: ``u`` within [u_min,
u_max] counts, every ``yh`` within [Y_COUNT_MIN, Y_COUNT_MAX], every ``duh``
within +-(u_max - u_min), ``u_prev`` within the limits, ``r_prev`` an
accepted setpoint or a reset's y0, the row and the delay; for the buffered
receiver every stored sample within the y range and ``yb_pos``. Those are
the ranges the accumulator bound of :mod:`codegen.design.fixed_formats` assumes, so EVA's
0 alarms under :data:`FIXED_WARN_FLAGS` (no signed overflow, in the
accumulator or anywhere; no shift of a negative value, left or right, nor by
too much; no division by zero; no wrap-around; no downcast that does not
fit) is the design-time bound checked on the code, for every input. The
differences from the float runs:

- ``-inline-calls <in_range>,<step>``: the range test, as ``is_finite``;
- ``-eva-widening-delay`` (the longest history + 3): a history is a shift
  register whose cells take their range one step after another; widened
  before they are all full, a cell still filling would be pushed to the
  bounds of its type;
- the buffered receiver's y is split into the classes within, below and
  above the y range; and its interpolation between the value read last
  sample and an older received one (``prev + div_round(yb - prev, span)``)
  lies between the two, a relation of three values that intervals cannot
  hold: the C asserts it (``interpolated``), EVA uses it, and WP proves it
  from the contract the harness gives ``div_round`` (``rounded``: between 0
  and num), which WP proves too (:data:`WINDOW_PROVERS`). WP's integer
  model takes the conversion back to the word as exact there; EVA proves
  that it is (no downcast alarm).

A limit of the receiver's proof: EVA sees a slot the receiver cleared (0)
and a received one as one interval, so ``yb_range`` and then ``yh_range``
are proved only when the y range holds 0 (a derived range, y0 -+ reach,
does when |y0| <= reach; a stated one may not, and then the proof fails
rather than passing wrongly).
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import io
import os
import re
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import jinja2

from verify.binding.cbuild import find_prefixes

from verify.static import StaticToolError, find_tool

__all__ = ["EVA_FLAGS", "FIXED_WARN_FLAGS", "FLOAT_PROVERS", "WARN_FLAGS", "WINDOW_PROVERS", "Property",
           "ProofError", "ProofResult", "Variant", "harness_text", "prove", "read_variant"]

HARNESS_TEMPLATE = Path(__file__).resolve().parent / "harness.c.j2"
HARNESS_NAME = "proof_harness.c"
TOOL = "verify.static.proof"

WARN_FLAGS = ("-warn-special-float", "none", "-warn-unsigned-overflow", "-warn-unsigned-downcast",
              "-warn-signed-downcast", "-warn-invalid-pointer")
# Fixed point: no floats; every signed overflow, shift of a negative value (left and right) and
# wrap-around is an alarm (shifts by too much and divisions by zero always are).
FIXED_WARN_FLAGS = ("-warn-signed-overflow", "-warn-left-shift-negative", "-warn-right-shift-negative",
                    "-warn-unsigned-overflow", "-warn-unsigned-downcast", "-warn-signed-downcast",
                    "-warn-invalid-pointer")
EVA_FLAGS = ("-eva", "-eva-domains", "equality", "-eva-partition-history", "3")
# Quiet parts of EVA's log that print every cell of the gain table.
_EVA_QUIET = ("-eva-msg-key=-initial-state,-final-states", "-eva-no-show-progress")
# Why3 provers, first found first used: for the window function's goals (integers only; z3 times
# out on its no-wrap goal), and for goals that mention floats (cvc4 of Debian 12 has no
# floating-point literals and aborts on them).
WINDOW_PROVERS = ("cvc4", "alt-ergo", "cvc5", "z3")
FLOAT_PROVERS = ("z3", "alt-ergo", "cvc5")
WP_TIMEOUT = 10      # s per goal: a provable one takes well under 1 s
RUN_TIMEOUT = 900    # s for the whole frama-c run

# Frama-C's consolidated statuses (-report-csv) -> ours.
_VALID = frozenset({"Valid"})
_INVALID_PREFIXES = ("Invalid", "Inconsistent")


class ProofError(StaticToolError):
    """The harness could not be built or analysed (not a failed proof: that is a result)."""


# --- the variant ------------------------------------------------------------------

# Integer macros: "12u", and the fixed-point ranges' "(-698237897)".
_DEFINE = re.compile(r"^\s*#\s*define\s+([A-Z][A-Z0-9_]*)\s+(\(-?\d+\)|\d+u?\b)", re.M)
_PROVENANCE = re.compile(r"generated by codegen \S+ from design sha256:[0-9a-f]{64}\s*\n\s*\*\s*"
                         r"\((?P<method>\w+), (?P<type>float32|float64|fixed)\)")
_REAL_TYPES = {"float": "float32", "double": "float64", "int16_t": "fixed", "int32_t": "fixed"}


@dataclass(frozen=True)
class Variant:
    """A generated variant as its header describes it: the macros without the prefix (``N_Y``, ``WINDOW``).

    ``real`` is the C type of the value type (``float``, ``double``,
    ``int32_t``, ``int16_t``); ``acc``, for a fixed-point variant, that of
    the accumulator (from the ``.c``, where its typedef is).
    """

    prefix: str
    method: str
    numeric_type: str
    macros: dict
    real: str = ""
    acc: str = ""

    def n(self, name: str) -> int:
        try:
            return self.macros[name]
        except KeyError:
            raise ProofError(f"{self.prefix}.h defines no {self.prefix.upper()}_{name}") from None

    @property
    def buffered(self) -> bool:
        return "N_BUF" in self.macros

    @property
    def fixed(self) -> bool:
        return self.numeric_type == "fixed"


def read_variant(c_dir: Path | str, prefix: str | None = None) -> Variant:
    """The variant ``prefix`` of ``c_dir`` (the only one when None): method, real type and macros from its header.

    Raises
    ------
    ProofError
        If the folder holds no such variant, several when none was named, or
        the header is not a generated one.
    """
    c_dir = Path(c_dir)
    prefixes = find_prefixes(c_dir) if c_dir.is_dir() else []
    if prefix is None:
        if len(prefixes) != 1:
            raise ProofError(f"{c_dir}: name the variant to prove (prefixes: {', '.join(prefixes) or 'none'})")
        prefix = prefixes[0]
    if prefix not in prefixes:
        raise ProofError(f"{c_dir}: no generated variant {prefix!r} (<prefix>.h, .c and _tables.c)")
    header = (c_dir / f"{prefix}.h").read_text(encoding="utf-8")
    real = re.search(rf"typedef\s+(float|double|int16_t|int32_t)\s+{re.escape(prefix)}_real_t\s*;", header)
    prov = _PROVENANCE.search(header[:600])
    if real is None or prov is None or _REAL_TYPES[real[1]] != prov["type"]:
        raise ProofError(f"{c_dir / (prefix + '.h')}: not a generated header (no real type or provenance)")
    up = prefix.upper() + "_"
    macros = {k[len(up):]: int(v.strip("()u")) for k, v in _DEFINE.findall(header) if k.startswith(up)}
    acc = ""
    if prov["type"] == "fixed":
        c_text = (c_dir / f"{prefix}.c").read_text(encoding="utf-8")
        m = re.search(rf"^typedef\s+(int32_t|int64_t)\s+{re.escape(prefix)}_acc_t\s*;", c_text, re.M)
        if m is None:
            raise ProofError(f"{c_dir / (prefix + '.c')}: no accumulator typedef ({prefix}_acc_t)")
        acc = m[1]
    return Variant(prefix, prov["method"], prov["type"], macros, real[1], acc)


def _names(prefix: str) -> dict[str, str]:
    """The generated names the harness uses: the prefix plus codegen.emit.context's suffixes."""
    lower = ("real_t", "in_t", "out_t", "instance_t", "init", "reset", "step", "tables", "mul", "msub", "sub", "add",
             "div", "is_finite", "window_push", "window_estimate", "real_max",
             "rescale", "in_range", "div_round", "buffer_slot")
    upper = ("N_DELAYS", "D_ROW0", "N_BUF", "Y_COUNT_MIN", "Y_COUNT_MAX", "SP_COUNT_MIN", "SP_COUNT_MAX")
    names = {s: f"{prefix}_{s}" for s in lower}
    names.update({s: f"{prefix.upper()}_{s}" for s in upper})
    return names


# --- the harness ------------------------------------------------------------------

@functools.lru_cache(maxsize=1)
def _template() -> jinja2.Template:
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(HARNESS_TEMPLATE.parent)),
                             undefined=jinja2.StrictUndefined, keep_trailing_newline=True,
                             trim_blocks=True, lstrip_blocks=True, autoescape=False)
    return env.get_template(HARNESS_TEMPLATE.name)


def harness_text(v: Variant) -> str:
    """The harness of variant ``v`` (see :func:`read_variant`)."""
    window = not v.buffered
    bits = {"int16_t": 16, "int32_t": 32}.get(v.real, 0)
    return _template().render(
        tool=TOOL, harness=HARNESS_NAME, prefix=v.prefix, method=v.method, numeric_type=v.numeric_type,
        fixed=v.fixed, real=v.real or ("float" if v.numeric_type == "float32" else "double"), acc=v.acc,
        word_min=f"({-(1 << (bits - 1))})" if bits else "", word_max=f"{(1 << (bits - 1)) - 1}" if bits else "",
        names=_names(v.prefix),
        interval="Frama_C_float_interval" if v.numeric_type == "float32" else "Frama_C_double_interval",
        files={"h": f"{v.prefix}.h", "c": f"{v.prefix}.c"},
        window=v.n("WINDOW") if window else 0, scheduled=bool(v.n("SCHEDULED")), buffered=v.buffered,
        n_y=v.n("N_Y"), n_du=v.n("N_DU"), n_buf=v.n("N_BUF") if v.buffered else 0,
    )


# --- the result -------------------------------------------------------------------

@dataclass(frozen=True)
class Property:
    """One ACSL property of the harness or of the generated C, with Frama-C's consolidated status."""

    file: str
    line: int
    function: str
    kind: str            # Frama-C's kind: "user assertion", "loop invariant", "postcondition", "unsigned_overflow", ...
    status: str          # "valid", "unknown" or "invalid"
    frama_c_status: str  # as Frama-C reports it ("Valid", "Unknown", "Partially proven", "Dead", ...)
    text: str
    name: str = ""       # the ACSL label (u_range, window, ...); "" for an unnamed one

    def describe(self) -> str:
        label = f" {self.name}" if self.name else ""
        return f"{self.file}:{self.line} ({self.function}) {self.kind}{label}: {self.text} [{self.frama_c_status}]"

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class ProofResult:
    """The proof of one variant: what ran, every property and EVA's alarm count.

    ``proved`` holds when the analysis ran to its end, EVA raised no alarm
    and every property is valid.
    """

    prefix: str
    method: str
    numeric_type: str
    tool: str                      # "Frama-C"
    version: str                   # "25.0-beta (Manganese)"
    flags: tuple[str, ...]         # every option of the frama-c run (EVA, then WP), the files excluded
    window_flags: tuple[str, ...]  # the options of the run that proves the window function alone, or ()
    provers: str                   # the SMT provers WP could use ("cvc4,z3"; "" when none was needed or found)
    properties: tuple[Property, ...]
    alarms: int                    # EVA's alarms, each a possible run-time error (-1: EVA printed no count)
    wp_goals: tuple[int, int]      # WP's (proved, total) over both runs
    seconds: float
    completed: bool                # EVA reached the end of the analysis
    missing: tuple[str, ...] = field(default=())  # labels of the harness that the report does not list
    notes: tuple[str, ...] = field(default=())

    @property
    def proved(self) -> bool:
        return (self.completed and self.alarms == 0 and not self.missing and bool(self.properties)
                and all(p.status == "valid" for p in self.properties))

    def counts(self) -> dict[str, int]:
        by = {s: sum(p.status == s for p in self.properties) for s in ("valid", "unknown", "invalid")}
        return {"properties": len(self.properties), **by, "alarms": self.alarms}

    def not_proved(self) -> list[str]:
        out = [p.describe() for p in self.properties if p.status != "valid"]
        if self.alarms:
            out.append(f"EVA raised {self.alarms} alarm(s): possible run-time errors" if self.alarms > 0
                       else "EVA's alarm count is missing from its log")
        if not self.completed:
            out.append("the analysis did not reach its end")
        out += [f"{HARNESS_NAME}: property {name} is missing from Frama-C's report" for name in self.missing]
        return out + list(self.notes if not self.proved else ())

    def summary(self) -> str:
        c = self.counts()
        prover = f", WP with {self.provers}" if self.provers else ""
        return (f"{self.prefix} ({self.method}, {self.numeric_type}): {self.tool} {self.version} (EVA{prover}): "
                f"{'PROVED' if self.proved else 'NOT PROVED'}, {c['valid']}/{c['properties']} properties valid, "
                f"{c['unknown']} unknown, {c['invalid']} invalid, {c['alarms']} alarms, {self.seconds:.1f} s")

    def to_dict(self) -> dict:
        return {"prefix": self.prefix, "method": self.method, "numeric_type": self.numeric_type,
                "tool": self.tool, "version": self.version, "flags": list(self.flags),
                "window_flags": list(self.window_flags), "provers": self.provers,
                "proved": self.proved, "counts": self.counts(), "wp_goals": list(self.wp_goals),
                "seconds": round(self.seconds, 3), "completed": self.completed, "missing": list(self.missing),
                "notes": list(self.notes),
                "properties": [p.to_dict() for p in self.properties]}


# --- running frama-c ----------------------------------------------------------------

@functools.lru_cache(maxsize=None)
def _version(frama_c: str) -> str:
    proc = subprocess.run([frama_c, "-version"], capture_output=True, text=True, stdin=subprocess.DEVNULL,
                          timeout=60)
    return (proc.stdout or proc.stderr).strip() or "unknown"


@dataclass(frozen=True)
class _Provers:
    """The Why3 provers found: one for the window's integer goals, one for goals that mention floats."""

    window: str = ""
    floats: str = ""
    env: tuple = ()  # (name, value) pairs that point WP at the Why3 config

    def wp(self, which: str) -> list[str]:
        # -wp-prover accumulates over -then stages, so each stage names only what it adds.
        prover = getattr(self, which)
        return ["-wp-prover", f"qed,{prover}" if prover else "qed", "-wp-timeout", str(WP_TIMEOUT)]


@functools.lru_cache(maxsize=1)
def _why3_config() -> str:
    """The Why3 config ``why3 config detect`` writes for this machine ("" without Why3); once per process."""
    why3 = shutil.which("why3")
    if why3 is None:
        return ""
    with tempfile.TemporaryDirectory(prefix="why3-") as tmp:
        conf = Path(tmp) / "why3.conf"
        try:
            subprocess.run([why3, "config", "detect"], capture_output=True, text=True, stdin=subprocess.DEVNULL,
                           env={**os.environ, "WHY3CONFIG": str(conf)}, timeout=120, check=False)
            return conf.read_text(encoding="utf-8")
        except (OSError, subprocess.TimeoutExpired):
            return ""


def _detect_provers(work: Path) -> _Provers:
    """The provers Why3 finds (:data:`WINDOW_PROVERS`, :data:`FLOAT_PROVERS`), its config written into ``work``.

    Never the user's ``~/.why3.conf``. Empty when Why3 or the provers are missing.
    """
    text = _why3_config()
    found = {m.lower() for m in re.findall(r'^name\s*=\s*"([^"]+)"', text, re.M)}
    if not found:
        return _Provers()
    conf = work / "why3.conf"
    conf.write_text(text, encoding="utf-8")
    first = lambda names: next((p for p in names if p in found), "")  # noqa: E731
    return _Provers(first(WINDOW_PROVERS), first(FLOAT_PROVERS), (("WHY3CONFIG", str(conf)),))


def _warn_flags(v: Variant) -> tuple[str, ...]:
    return FIXED_WARN_FLAGS if v.fixed else WARN_FLAGS


def _window_flags(v: Variant, provers: _Provers) -> list[str]:
    """The window function alone: its contract and every run-time-error assertion in it, by WP.

    A run of its own: after EVA, WP adds no run-time-error assertion to a
    function that EVA took by its contract, and EVA marks the assertions of a
    body it did not analyse as dead.
    """
    return [*_warn_flags(v), "-wp", "-wp-fct", f"{v.prefix}_window_push", "-wp-rte", *provers.wp("window"),
            *_REPORT("window.csv")]


def _main_flags(v: Variant, provers: _Provers) -> list[str]:
    """EVA over the harness, then WP on what EVA took as given or cannot decide."""
    p = v.prefix
    sizes = [v.n("N_Y"), v.n("N_DU")] + ([v.n("N_BUF")] if v.buffered else [v.n("WINDOW")])
    inlined = f"{p}_{'in_range' if v.fixed else 'is_finite'},{p}_step"
    flags = ["-main", "main", "-inline-calls", inlined, "-remove-inlined", inlined, *_warn_flags(v), *EVA_FLAGS,
             "-eva-auto-loop-unroll", str(max(sizes) + 1), *_EVA_QUIET]
    if v.fixed:
        # The histories are shift registers: a cell takes its range only when the one before it has,
        # one step later. Widened before they are all full, a cell still filling would be widened
        # past its range (to the type's bounds), so widening waits for the longest to fill.
        flags += ["-eva-widening-delay", str(max(sizes) + 3)]
    if not v.buffered:
        flags += ["-eva-use-spec", f"{p}_window_push"]
    flags += ["-from-verify-assigns"]  # the harness's assigns clauses, checked against EVA's results
    if v.buffered and v.fixed:
        # The interpolation between two received values stays between them: asserted in the C,
        # proved from the rounded division's contract, which is proved too; and the assigns of
        # the step's own loops (none when it is unrolled).
        flags += ["-then", "-wp", "-wp-fct", f"main,{p}_buffer_read,{p}_div_round",
                  "-wp-prop", "interpolated,rounded,@assigns", "-wp-no-init-const", *provers.wp("window")]
    elif v.buffered:
        # The assigns of the step's own loops (none when it is unrolled).
        flags += ["-then", "-wp", "-wp-fct", "main", "-wp-prop", "@assigns", "-wp-no-init-const",
                  *provers.wp("floats")]
    else:
        # The harness's loop invariant, the delay relation and the assigns of the step's own loops
        # (the gain table's initialiser is of no use there and only slows it); then the window
        # function's contract, which EVA used. Every property of that function is named window
        # or is an assigns clause, since -wp-prop accumulates over the stages too.
        flags += ["-then", "-wp", "-wp-fct", "main", "-wp-prop", "window,delay,@assigns", "-wp-no-init-const",
                  *provers.wp("floats"),
                  "-then", "-wp-fct", f"{p}_window_push", *provers.wp("window")]
    return flags + _REPORT("report.csv")


def _REPORT(name: str) -> list[str]:
    # -report-untried: a property no tool tried is listed (and not proved) rather than left out.
    return ["-then", "-report-untried", "-report-csv", name]


_ALARMS = re.compile(r"(\d+|No) alarms? generated by the analysis")
_WP_GOALS = re.compile(r"\[wp\] Proved goals:\s+(\d+)\s*/\s*(\d+)")


_LABEL = re.compile(r"\b(?:assert|invariant|requires|ensures)\s+([A-Za-z_]\w*)\s*:")


def _labels(harness: str) -> dict[int, str]:
    """Line -> ACSL label of the harness's named clauses (the report prints some without their label)."""
    out = {}
    for n, line in enumerate(harness.splitlines(), start=1):
        m = _LABEL.search(line)
        if m:
            out[n] = m[1]
    return out


def _parse_report(text: str, own_files: set[str], labels: dict[int, str] | None = None,
                  file_labels: dict[str, dict[int, str]] | None = None) -> list[Property]:
    """The rows of ``-report-csv`` about ``own_files`` (the libc's specifications left out).

    ``labels`` names the harness's properties by line (see :func:`_labels`);
    ``file_labels`` those of other files by name (the variant's own ACSL, e.g.
    the fixed-point receiver's ``interpolated``).
    """
    rows: list[list[str]] = []
    for line in text.splitlines()[1:]:
        cells = next(csv.reader(io.StringIO(line), delimiter="\t", quoting=csv.QUOTE_NONE))
        if len(cells) >= 7:
            rows.append(cells[:6] + ["\t".join(cells[6:])])
        elif rows:  # a property printed over several lines
            rows[-1][6] += " " + line.strip()
    out = []
    for _directory, file, line, function, kind, status, prop in rows:
        if file not in own_files:
            continue
        ours = ("valid" if status in _VALID else
                "invalid" if status.startswith(_INVALID_PREFIXES) else "unknown")
        n = int(line) if line.isdigit() else 0
        text = " ".join(prop.split())
        label = re.match(r"([A-Za-z_]\w*):\s", text)
        name = (labels or {}).get(n, "") if file == HARNESS_NAME else (file_labels or {}).get(file, {}).get(n, "")
        out.append(Property(file, n, function, kind, ours, status, text, name or (label[1] if label else "")))
    return out


def prove(c_dir: Path | str, prefix: str | None = None, *, timeout: float = RUN_TIMEOUT,
          keep: Path | str | None = None) -> ProofResult:
    """Prove variant ``prefix`` of ``c_dir`` with Frama-C (EVA, and WP for the delay window).

    Parameters
    ----------
    c_dir : path
        A folder of generated C; only the variant's four files are copied.
    prefix : str, optional
        The variant; may be left out when the folder holds one.
    timeout : float
        Seconds for each frama-c run (two with a delay window: the window function, then the rest).
    keep : path, optional
        A folder to copy the harness, the log and the report into (for a reader).

    Returns
    -------
    ProofResult
        Whether every property was proved, and each with its status.

    Raises
    ------
    ToolNotFoundError
        If ``frama-c`` is not installed.
    ProofError
        If the variant cannot be read, or frama-c fails or does not finish.

    Examples
    --------
    >>> r = prove("generated_c", "clutch_gpc")          # doctest: +SKIP
    >>> r.proved, r.counts()["alarms"]                  # doctest: +SKIP
    (True, 0)
    """
    c_dir = Path(c_dir)
    v = read_variant(c_dir, prefix)
    frama_c = find_tool("frama-c")
    version = _version(frama_c)
    own = {HARNESS_NAME, f"{v.prefix}.c", f"{v.prefix}.h", f"{v.prefix}_tables.c", f"{v.prefix}_tables.h"}
    files = [HARNESS_NAME, f"{v.prefix}_tables.c"]
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix=f"proof-{v.prefix}-") as tmp:
        work = Path(tmp)
        for suffix in (".h", ".c", "_tables.h", "_tables.c"):
            shutil.copyfile(c_dir / f"{v.prefix}{suffix}", work / f"{v.prefix}{suffix}")
        harness = harness_text(v)
        (work / HARNESS_NAME).write_text(harness, encoding="utf-8")
        # The variant's own named ACSL (none in a float variant).
        c_labels = {f"{v.prefix}.c": _labels((work / f"{v.prefix}.c").read_text(encoding="utf-8"))}
        provers = _detect_provers(work)
        env = dict(provers.env)
        # (what, flags, report, the functions whose properties it decides: None for all)
        runs = [("main", _main_flags(v, provers), "report.csv", None)]
        if not v.buffered:
            runs.insert(0, ("window", _window_flags(v, provers), "window.csv", {f"{v.prefix}_window_push"}))
        logs, props = [], {}
        try:
            for what, flags, csv_name, decides in runs:
                log = _run(frama_c, [*files, *flags], work, env, timeout, f"{what} run on {v.prefix}")
                logs.append(log)
                for prop in _parse_report((work / csv_name).read_text(encoding="utf-8"), own, _labels(harness),
                                          c_labels):
                    if decides is not None and prop.function not in decides:
                        continue  # the window run tries nothing else
                    key = (prop.file, prop.line, prop.kind, prop.text)
                    props[key] = _combine(props[key], prop) if key in props else prop
        finally:
            if keep is not None:
                _keep(work, Path(keep), v.prefix, logs)
    seconds = time.monotonic() - t0
    main_log = logs[-1]
    m = _ALARMS.search(main_log)
    goals = [(int(a), int(b)) for log in logs for a, b in _WP_GOALS.findall(log)]
    notes = []
    if (v.fixed or not v.buffered) and not provers.window:
        what = "the interpolation's contract" if v.buffered else "the delay window's contract"
        notes.append(f"no SMT prover for WP ({what}): install why3 and cvc4 "
                     "(`apt-get install --no-install-recommends why3 cvc4`)")
    if m is None:
        notes.append("EVA printed no alarm count")
    return ProofResult(
        prefix=v.prefix, method=v.method, numeric_type=v.numeric_type, tool="Frama-C", version=version,
        flags=tuple(runs[-1][1]), window_flags=tuple(runs[0][1]) if len(runs) > 1 else (),
        provers=",".join(x for x in (provers.window, provers.floats) if x),
        properties=tuple(sorted(props.values(), key=lambda p: (p.file, p.line, p.kind, p.text))),
        alarms=(0 if m[1] == "No" else int(m[1])) if m else -1,
        wp_goals=(sum(a for a, _ in goals), sum(b for _, b in goals)), seconds=seconds,
        completed="[eva] done for function main" in main_log,
        # A dropped annotation must not pass for a proved one.
        missing=tuple(sorted((set(_labels(harness).values()) | {n for ls in c_labels.values() for n in ls.values()})
                             - {p.name for p in props.values()})),
        notes=tuple(notes))


def _combine(a: Property, b: Property) -> Property:
    """One property as two runs on the same code report it: invalid in either, else valid in either."""
    for status in ("invalid", "valid"):
        for p in (a, b):
            if p.status == status:
                return p
    return a


def _run(frama_c: str, args: list[str], work: Path, env: dict, timeout: float, what: str) -> str:
    """One frama-c run in ``work``; its log. A failed or unfinished run is a :class:`ProofError`."""
    try:
        proc = subprocess.run([frama_c, *args], cwd=work, capture_output=True, text=True,
                              stdin=subprocess.DEVNULL, timeout=timeout,
                              # frama-c resolves relative names against $PWD, not its working directory
                              env={**os.environ, **env, "PWD": str(work)})
    except subprocess.TimeoutExpired:
        raise ProofError(f"frama-c ({what}) did not finish within {timeout:g} s") from None
    log = proc.stdout + proc.stderr
    if proc.returncode != 0:
        tail = "\n".join(log.strip().splitlines()[-25:])
        raise ProofError(f"frama-c ({what}) failed with exit status {proc.returncode}:\n{tail}")
    return log


def _keep(work: Path, keep: Path, prefix: str, logs: list[str]) -> None:
    """Copy the harness, the reports and the logs for a reader."""
    keep.mkdir(parents=True, exist_ok=True)
    for name in (HARNESS_NAME, "window.csv", "report.csv"):
        if (work / name).is_file():
            shutil.copyfile(work / name, keep / f"{prefix}_{name}")
    (keep / f"{prefix}_frama-c.log").write_text("\n".join(logs), encoding="utf-8")
