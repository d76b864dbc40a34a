"""The C names a generated file set declares: identifier rules, the prefix check, the file names."""

from __future__ import annotations

import re

from codegen.base.errors import CodegenError

__all__ = [
    "C_RESERVED_WORDS",
    "GENERATED_FILES",
    "RenderError",
    "check_c_identifier",
    "check_prefix",
    "file_names",
    "generated_names",
]


# C99 6.4.2.1 / 5.2.4.1: 31 significant initial characters are guaranteed
# for external identifiers, 63 for the others (macros, types, statics).
_EXTERNAL_LIMIT, _INTERNAL_LIMIT = 31, 63


# C99 keywords plus C11 ones a C99 compiler may still reserve; names that a
# generated file declares must avoid them.
C_RESERVED_WORDS = frozenset(
    """auto break case char const continue default do double else enum extern
    float for goto if inline int long register restrict return short signed
    sizeof static struct switch typedef union unsigned void volatile while
    _Bool _Complex _Imaginary _Alignas _Alignof _Atomic _Generic _Noreturn
    _Static_assert _Thread_local bool true false NULL""".split()
)


_C_IDENTIFIER = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")


def check_c_identifier(name: str) -> str | None:
    """Return why ``name`` cannot be a C symbol prefix, or None if it can.

    Only ASCII letters, digits and underscores are allowed, starting with a
    letter (identifiers starting with an underscore are reserved in C), no
    keyword, and no double underscore anywhere (also reserved).
    """
    if not isinstance(name, str) or not _C_IDENTIFIER.match(name):
        return "must be an ASCII C identifier starting with a letter ([A-Za-z][A-Za-z0-9_]*)"
    if name in C_RESERVED_WORDS:
        return "is a C keyword"
    if "__" in name:
        return "must not contain a double underscore (reserved in C)"
    if len(name) > 24:
        return "must be at most 24 characters (generated names append suffixes)"
    return None


# One template per generated file: (template, file name pattern).
GENERATED_FILES = (
    ("gpc.h.j2", "{p}.h"),
    ("gpc.c.j2", "{p}.c"),
    ("gpc_tables.h.j2", "{p}_tables.h"),
    ("gpc_tables.c.j2", "{p}_tables.c"),
)


# Every name a generated file declares is the prefix plus one of these
# (macros are upper case). Kept in one place so they can be validated and
# checked for collisions between prefixes that share a folder.
_FUNCTIONS = ("_init", "_reset", "_step")


_OBJECTS = ("_tables",)


# (``_real_max`` is a file-local macro of the .c, named in lower case like the typed constant it is.)
_STATIC = ("_real_max", "_mul", "_sub", "_add", "_div", "_is_finite", "_window_push", "_window_estimate",
           "_buffer_read", "_buffer_slot", "_start", "_rescale", "_div_round", "_in_range")


_TYPES = ("_real_t", "_in_t", "_out_t", "_instance_t", "_row_t", "_tables_t", "_acc_t", "_uacc_t")


_MACROS = ("_H", "_TABLES_H", "_N_DELAYS", "_N_Y", "_N_DU", "_WINDOW", "_D_MIN", "_D_MAX",
           "_D_ROW0", "_SCHEDULED", "_TAU_EVERY_SAMPLE", "_STATUS_SATURATED",
           "_STATUS_MEASUREMENT_MISSING", "_STATUS_DELAY_CLAMPED", "_STATUS_NONFINITE_INPUT",
           "_STATUS_BUFFER_GAP", "_STATUS_RESET_FALLBACK", "_BUFFER_DELAY", "_N_BUF",
           # fixed point (codegen.emit.fixed_context)
           "_STATUS_INPUT_RANGE", "_FRAC_Y", "_FRAC_U", "_FRAC_S", "_FRAC_R", "_FRAC_ACC", "_ACC_SHIFT",
           "_Y_COUNT_MIN", "_Y_COUNT_MAX", "_SP_COUNT_MIN", "_SP_COUNT_MAX",
           "_Y_TO_COUNTS", "_U_FROM_COUNTS")


_FILE_SUFFIXES = tuple(pattern[3:] for _, pattern in GENERATED_FILES)  # ".h", ".c", "_tables.h", ...


def _collision_endings() -> frozenset[str]:
    """Endings x such that prefix p + x and p would generate one same name.

    p + s1 == (p + x) + s2 for suffixes s1, s2 exactly when s1 == x + s2;
    compared case-insensitively, because macros are the upper-case prefix.
    """
    suffixes = {s.lower() for s in _FUNCTIONS + _OBJECTS + _STATIC + _TYPES + _MACROS + _FILE_SUFFIXES}
    return frozenset(s1[: len(s1) - len(s2)] for s1 in suffixes for s2 in suffixes
                     if s1 != s2 and s1.endswith(s2))


_COLLISION_ENDINGS = _collision_endings()


# C99 7.26 future library directions: external identifiers with these
# beginnings are always reserved (7.1.3); int/uint..._t typedef names are
# reserved once <stdint.h> is included, which the generated header does.
_RESERVED_BEGINNINGS = (
    (re.compile(r"(is|to)[a-z]"), "<ctype.h> (C99 7.26.2)"),
    (re.compile(r"(str|mem|wcs)[a-z]"), "<string.h>/<stdlib.h>/<wchar.h> (C99 7.26.10-12)"),
    (re.compile(r"u?int"), "<stdint.h> (C99 7.26.8: int*/uint* ..._t, INT*/UINT* ..._MAX/_MIN)"),
    (re.compile(r"(atomic|memory_order)_"), "<stdatomic.h> (C11 7.31.8)"),
    (re.compile(r"(cnd|mtx|thrd|tss)_"), "<threads.h> (C11 7.31.15)"),
)


class RenderError(CodegenError):
    """The design cannot be rendered into C (bad name, non-finite number, unsupported shape)."""


def check_prefix(prefix: str) -> None:
    """Raise :class:`RenderError` unless every C name built from ``prefix`` is valid and unreserved.

    On top of :func:`codegen.base.cnames.check_c_identifier` (ASCII identifier,
    letter first, no keyword, no double underscore, at most 24 characters):
    no trailing underscore (``p_`` + ``_step`` would hold ``__``), no
    beginning the C standard reserves for its library, and no ending that
    makes a generated name equal one generated for a shorter prefix in the
    same folder (e.g. ``x_tables``: its header ``x_tables.h`` is the internal
    header of prefix ``x``).
    """
    why = check_c_identifier(prefix)
    if why is not None:
        raise RenderError(f"prefix {prefix!r} {why}")
    if prefix.endswith("_"):
        raise RenderError(f"prefix {prefix!r} must not end with '_' (generated names would hold '__')")
    for pattern, where in _RESERVED_BEGINNINGS:
        if pattern.match(prefix):
            raise RenderError(f"prefix {prefix!r} begins like names reserved for {where}")
    low = prefix.lower()
    for ending in sorted(_COLLISION_ENDINGS):
        if low.endswith(ending):
            raise RenderError(f"prefix {prefix!r} ends with {ending!r}, a suffix the generator "
                              "appends: its names would collide with those of a shorter prefix")


_IDENT = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")


def generated_names(prefix: str) -> dict[str, str]:
    """All names for ``prefix``, each checked (identifier, no ``__``, significant length)."""
    check_prefix(prefix)
    upper = prefix.upper()
    names = {}
    for group, limit, base in ((_FUNCTIONS + _OBJECTS, _EXTERNAL_LIMIT, prefix),
                               (_STATIC + _TYPES, _INTERNAL_LIMIT, prefix),
                               (_MACROS, _INTERNAL_LIMIT, upper)):
        for suffix in group:
            name = base + suffix
            if not _IDENT.match(name) or "__" in name:
                raise RenderError(f"generated name {name!r} is not a valid C identifier")
            if len(name) > limit:
                raise RenderError(f"generated name {name!r} is longer than the {limit} significant "
                                  f"characters C99 guarantees; use a shorter prefix than {prefix!r}")
            names[suffix.lstrip("_")] = name
    return names


def file_names(prefix: str) -> tuple[str, ...]:
    """The files rendered for ``prefix``, in a fixed order."""
    return tuple(pattern.format(p=prefix) for _, pattern in GENERATED_FILES)
