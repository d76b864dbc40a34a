"""The batched SIL's C side: the runner built beside the generated C, its binding, and the twin's image in the C's layout.

:func:`build_batch_module` compiles the verifier-side runner
(``verify/runner/batch.c``) into the cffi module beside the generated C;
:class:`BatchBinding` binds one prefix of it (the scalar binding, the
``*_many`` calls and the struct layouts); :class:`StructBlock` is M
instance structs followed by their M output structs in one buffer; and
:class:`TwinImage` packs the batch twin's state and outputs into a block of
that layout, so one array equality compares all M instances
(:mod:`verify.sil.batched`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from codegen.base.resources import package_path
from codegen.law.gpc_batch import BatchGpcController

from verify.binding.cbuild import DEFAULT_BUILD_ROOT, ExtraSource, build_module, find_prefixes
from verify.binding.twin import REAL, CBinding, StructLayout, VerifyError

__all__ = ["RUNNER_SOURCE", "runner_sources", "build_batch_module", "StructBlock", "BatchBinding", "TwinImage"]

RUNNER_SOURCE = package_path("verify", "runner", "batch.c")

_RUNNER_CDEF = """\
void {p}_init_many({p}_instance_t *inst, size_t m);
void {p}_reset_many({p}_instance_t *inst, size_t m, {p}_real_t u0, {p}_real_t y0);
void {p}_step_many({p}_instance_t *inst, const {p}_in_t *in, {p}_out_t *out, size_t m);
"""


# --- the runner and its binding ---------------------------------------------------------

def runner_sources(prefixes: Sequence[str]) -> list[ExtraSource]:
    """The batch runner once per prefix, as extra sources of :func:`verify.binding.cbuild.build_module`."""
    return [ExtraSource(name=f"batch_{p}", source=RUNNER_SOURCE,
                        defines=(f"-DGPC_PREFIX={p}", f'-DGPC_HEADER="{p}.h"'), cdef=_RUNNER_CDEF.format(p=p))
            for p in prefixes]


def build_batch_module(c_dir: Path | str, *, prefixes: list[str] | None = None,
                       build_root: Path | str = DEFAULT_BUILD_ROOT, cc: str | None = None):
    """:func:`verify.binding.cbuild.build_module` of the generated C in ``c_dir`` with the batch runner of each prefix.

    The module has every name the plain build has (a :class:`verify.binding.twin.CBinding`
    works on it) plus ``<prefix>_init_many``, ``_reset_many`` and ``_step_many``.

    Raises
    ------
    CBuildError, FileNotFoundError
        As :func:`verify.binding.cbuild.build_module`.
    """
    prefixes = find_prefixes(c_dir) if prefixes is None else list(prefixes)
    return build_module(c_dir, prefixes=prefixes, build_root=build_root, cc=cc,
                        extra_sources=runner_sources(prefixes))


class StructBlock:
    """M instance structs followed by their M output structs, in one buffer, with numpy views of both parts."""

    def __init__(self, buf: np.ndarray, m: int, state: StructLayout, outputs: StructLayout):
        self.m = m
        self.state_size = m * state.size
        self.u8 = buf
        # The whole block as the widest unsigned words that divide it: one equality compares it all.
        width = next(w for w in (8, 4, 2, 1) if buf.nbytes % w == 0 and self.state_size % w == 0)
        self.words = buf.view({8: np.uint64, 4: np.uint32, 2: np.uint16, 1: np.uint8}[width])
        self.state = np.ndarray((m,), dtype=state.numpy_dtype(), buffer=buf, offset=0)
        self.out = np.ndarray((m,), dtype=outputs.numpy_dtype(), buffer=buf, offset=self.state_size)
        self.state_rows = buf[:self.state_size].reshape(m, state.size)
        self.out_rows = buf[self.state_size:].reshape(m, outputs.size)


class _CArrays:
    """The C side of one batch: the instance/output block and the inputs, as cffi pointers and numpy views."""

    def __init__(self, bb: "BatchBinding", m: int):
        ffi, p = bb.ffi, bb.prefix
        st, out = bb.state, bb.outputs
        total = m * (st.size + out.size)
        # One allocation (zeroed by cffi, so the padding starts at zero as in the twin's image);
        # the output structs start at m * sizeof(instance), a multiple of their alignment.
        if ffi.alignof(f"{p}_out_t") > ffi.alignof(f"{p}_instance_t"):
            raise VerifyError(f"{p}: the output struct is more strictly aligned than the instance struct")
        self._mem = ffi.new("char[]", total)
        self.inst = ffi.cast(f"{p}_instance_t *", self._mem)
        self.out = ffi.cast(f"{p}_out_t *", self._mem + m * st.size)
        self.block = StructBlock(np.frombuffer(ffi.buffer(self._mem, total), dtype=np.uint8), m, st, out)
        self.inp_c = ffi.new(f"{p}_in_t[]", m)
        self.inp = np.frombuffer(ffi.buffer(self.inp_c), dtype=bb.inputs.numpy_dtype())


class BatchBinding:
    """One prefix of a module from :func:`build_batch_module`: the scalar binding and the batch runner.

    ``scalar`` is the :class:`verify.binding.twin.CBinding` of the same module (the
    scalar rerun uses it); ``state``, ``outputs`` and ``inputs`` are the
    struct layouts read from cffi.

    Raises
    ------
    VerifyError
        When the module lacks a public name of the prefix or the runner
        (built without :func:`build_batch_module`), or the real type is not
        float32 or float64.
    """

    def __init__(self, module, prefix: str, numeric_type: str):
        if numeric_type not in REAL:
            raise VerifyError(f"{prefix}: batched SIL runs float32 and float64 variants (got {numeric_type}); "
                              f"use the scalar SIL")
        self.scalar = CBinding(module, prefix, numeric_type)
        self.ffi, self.lib, self.prefix, self.numeric_type = module.ffi, module.lib, prefix, numeric_type
        try:
            self.init_many = getattr(self.lib, f"{prefix}_init_many")
            self.reset_many = getattr(self.lib, f"{prefix}_reset_many")
            self.step_many = getattr(self.lib, f"{prefix}_step_many")
        except AttributeError:
            raise VerifyError(f"{prefix}: the module has no batch runner (build it with "
                              f"verify.sil.batched.build_batch_module)") from None
        self.state = self.scalar.state
        self.outputs = self.scalar.outputs
        self.inputs = StructLayout.of(self.ffi, f"{prefix}_in_t", f"{prefix}_real_t", numeric_type)

    def arrays(self, m: int) -> _CArrays:
        """Fresh, zeroed C arrays for ``m`` instances."""
        return _CArrays(self, m)


# --- the twin's image ---------------------------------------------------------------------

# C field -> the batch twin's array: (m,), (count, m) ("rows") or (m, count) ("cols").
# A C field missing here, or one of these the C lacks, is an interface error.
_STATE = {
    "yh": ("rows", lambda t: t.yh), "duh": ("rows", lambda t: t.duh), "u_prev": ("one", lambda t: t.u_prev),
    "r_prev": ("one", lambda t: t.r_prev), "tau_ring": ("cols", lambda t: t.tau_ring),
    "tau_sum": ("one", lambda t: t.tau_sum), "tau_pos": ("one", lambda t: t.tau_pos),
    "tau_count": ("one", lambda t: t.tau_count), "seen": ("one", lambda t: t.seen), "row": ("one", lambda t: t.row),
    "status": ("one", lambda t: t.status),
}
_BUFFERED = {k: v for k, v in _STATE.items() if not k.startswith("tau_")}
_BUFFERED.update({"yb": ("rows", lambda t: t.yb), "yb_have": ("rows", lambda t: t.yb_have),
                  "yb_pos": ("one", lambda t: t.yb_pos)})
_OUT = {"u": ("one", None), "delay": ("one", lambda t: t.active_delay), "row": ("one", lambda t: t.row),
        "status": ("one", lambda t: t.out_status)}
_UINT = {1: np.uint8, 2: np.uint16, 4: np.uint32, 8: np.uint64}


class _WordPacker:
    """Packs (m,)-shaped field values into m structs of one layout, through a (words, m) matrix.

    The struct is cut into words of the real type's size: row w of the
    matrix holds word w of every instance, so a real field (or any whole
    word) is one contiguous row and the twin's values go in with contiguous
    copies; smaller fields are strided views into their word. The image is
    then the matrix transposed, one copy. Padding bytes stay zero.
    """

    def __init__(self, layout: StructLayout, m: int, word: int, mapping: dict, what: str):
        names = [f.name for f in layout.fields]
        missing = [n for n in names if n not in mapping]
        extra = sorted(set(mapping) - set(names))
        if missing:
            raise VerifyError(f"the C {what} has field(s) {', '.join(missing)} that the batch twin does not know")
        if extra:
            raise VerifyError(f"the C {what} lacks field(s) {', '.join(extra)} of the batch twin")
        if layout.size % word:
            raise VerifyError(f"the C {what} of {layout.size} bytes is not a whole number of {word}-byte words")
        self.m, self.words = m, layout.size // word
        self.matrix = np.zeros((self.words, m), dtype=_UINT[word])
        by_byte = self.matrix.view(np.uint8).reshape(self.words, m, word)
        dt = layout.numpy_dtype()
        self.plan = []       # (destination view, kind, getter, element index or None)
        self.views = {}      # field -> (count, m) view, or a list of (m,) views
        for f in layout.fields:
            kind, get = mapping[f.name]
            base = dt.fields[f.name][0].base
            if f.size == word and f.offset % word == 0:
                r0 = f.offset // word
                view = self.matrix[r0:r0 + f.count].view(base)
                self.views[f.name] = view
                self.plan.append((view, kind, get, None))
            elif f.size < word:
                parts = []
                for j in range(f.count):
                    at = f.offset + j * f.size
                    parts.append(by_byte[at // word, :, at % word:at % word + f.size].view(base)[:, 0])
                self.views[f.name] = parts
                for j, view in enumerate(parts):
                    self.plan.append((view, kind, get, None if kind == "one" else j))
            else:
                raise VerifyError(f"the C {what}: field {f.name} of {f.size} bytes is wider than a {word}-byte word")

    def pack(self, t) -> None:
        for dest, kind, get, j in self.plan:
            if get is None:
                continue
            src = get(t)
            if j is not None:
                src = src[j] if kind == "rows" else src[:, j]
            elif kind == "cols":
                src = src.T
            elif kind == "one" and dest.ndim == 2:
                src = src[None, :]
            dest[...] = src

    def transpose_into(self, words: np.ndarray) -> None:
        np.copyto(words, self.matrix.T)


class TwinImage:
    """The batch twin's state and outputs packed into a block of the C's layout."""

    def __init__(self, bb: BatchBinding, m: int, buffered: bool):
        word = np.dtype(REAL[bb.numeric_type]).itemsize
        self.block = StructBlock(np.zeros(m * (bb.state.size + bb.outputs.size), dtype=np.uint8), m, bb.state,
                            bb.outputs)
        self.state = _WordPacker(bb.state, m, word, _BUFFERED if buffered else _STATE, "instance struct")
        self.out = _WordPacker(bb.outputs, m, word, _OUT, "output struct")
        self._u = self.out.views["u"][0]  # a real: one whole word
        w = _UINT[word]
        self._state_words = self.block.u8[:self.block.state_size].view(w).reshape(m, self.state.words)
        self._out_words = self.block.u8[self.block.state_size:].view(w).reshape(m, self.out.words)

    def pack_state(self, t: BatchGpcController) -> None:
        self.state.pack(t)
        self.state.transpose_into(self._state_words)

    def pack(self, t: BatchGpcController, u: np.ndarray) -> None:
        self.state.pack(t)
        self._u[...] = u
        self.out.pack(t)
        self.state.transpose_into(self._state_words)
        self.out.transpose_into(self._out_words)

    def take_padding(self, c: "StructBlock") -> None:
        """Make the image's padding the C's (the fields are equal): the words of the C, transposed back."""
        w = self._state_words.dtype
        np.copyto(self.state.matrix, c.u8[:c.state_size].view(w).reshape(self.block.m, -1).T)
        np.copyto(self.out.matrix, c.u8[c.state_size:].view(w).reshape(self.block.m, -1).T)
        self.block.u8[...] = c.u8
