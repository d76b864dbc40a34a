"""``codegen fmu``: the FMU of the configured variant, made in memory and written atomically as one .fmu file."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from codegen.base.config import Config
from codegen.base.files import check_output, write_files_atomic
from codegen.emit.build import variant_context
from codegen.emit.context import render_variant
from codegen.emit.fmu.description import build_description, model_description
from codegen.emit.fmu.glue import glue_name, render_glue
from codegen.emit.fmu.host import HEADER_DIR, compile_binary
from codegen.emit.fmu.interface import FmuError, FmuInterface, fmu_interface
from codegen.emit.fmu.package import fmu_archive

__all__ = ["FmuResult", "LICENSE_ENTRY", "default_out", "fmu_sources", "fmu_files", "build_fmu"]

LICENSE_ENTRY = "documentation/licenses/fmi-headers-LICENSE.txt"


@dataclass(frozen=True)
class FmuResult:
    """What :func:`build_fmu` wrote.

    Attributes
    ----------
    path : Path
        The .fmu file.
    interface : FmuInterface
        Its variables, sample time, description and token.
    entries : tuple of str
        The archive's entries, in order.
    binary : str or None
        The host binary's entry (``binaries/<platform>/<library>``), None for a source FMU.
    size : int
        Bytes of the .fmu file.
    """

    path: Path
    interface: FmuInterface
    entries: tuple[str, ...]
    binary: str | None
    size: int


def default_out(cfg: Config) -> Path:
    """``<prefix>.fmu`` in the current folder."""
    return Path(f"{cfg.codegen.prefix}.fmu")


def _config(cfg: Config, numeric_type: str | None) -> Config:
    if numeric_type is None:
        return cfg
    return dataclasses.replace(cfg, codegen=dataclasses.replace(cfg.codegen, numeric_type=numeric_type))


def fmu_sources(cfg: Config, *, fmi: int = 2, numeric_type: str | None = None) -> tuple[FmuInterface, dict[str, str]]:
    """The interface and ``sources/`` of the FMU: the C ``codegen build`` writes, unchanged, and the FMI glue.

    Parameters
    ----------
    cfg : Config
        Validated configuration; its ``[codegen]`` variant is the FMU's.
    fmi : int
        FMI version, 2 or 3.
    numeric_type : str, optional
        Overrides ``codegen.numeric_type`` (as ``codegen build --numeric-type``).

    Returns
    -------
    (FmuInterface, dict)
        The interface and ``{file name: text}`` of ``sources/`` (FMI 3.0: with ``buildDescription.xml``).

    Raises
    ------
    FmuError, codegen.design.gpc.DesignError, codegen.base.cnames.RenderError
        An FMI version other than 2 or 3, an impossible design or name (all ValueError).
    """
    cfg = _config(cfg, numeric_type)
    md_ctx = variant_context(cfg)  # designs and checks, as codegen build does
    md = fmu_interface(md_ctx, T=cfg.T, fmi=fmi, y_unit=cfg.model.y_unit, u_unit=cfg.model.u_unit)
    sources = dict(render_variant(md_ctx))
    sources[glue_name(md.model_identifier, fmi)] = render_glue(md, md_ctx)
    if fmi == 3:
        sources["buildDescription.xml"] = build_description(md, _compiled(sources))
    return md, sources


def _compiled(sources: dict[str, str]) -> list[str]:
    return sorted(n for n in sources if n.endswith(".c"))


def fmu_files(cfg: Config, *, fmi: int = 2, numeric_type: str | None = None, binary: bool = True,
              cc: str | None = None, extra_flags: tuple[str, ...] = ()) -> tuple[FmuInterface, dict[str, bytes | str]]:
    """Every file of the FMU, ``{archive path: content}``: modelDescription.xml, sources/, the host binary.

    With the binary comes :data:`LICENSE_ENTRY`, the license of the FMI headers it was compiled with.

    ``binary=False`` leaves the binary out (a source FMU only); ``cc`` and ``extra_flags`` are
    :func:`codegen.emit.fmu.host.compile_binary`'s. Other arguments as :func:`fmu_sources`.
    """
    md, sources = fmu_sources(cfg, fmi=fmi, numeric_type=numeric_type)
    files: dict[str, bytes | str] = {"modelDescription.xml": model_description(md, _compiled(sources))}
    files.update({f"sources/{name}": text for name, text in sources.items()})
    if binary:
        path, blob = compile_binary(sources, md.model_identifier, fmi, cc=cc, extra_flags=extra_flags)
        files[path] = blob
        # The binary is compiled with the standard's BSD-2-Clause headers, whose license asks a binary
        # distribution to carry the notice; FMI's place for it is documentation/licenses/.
        files[LICENSE_ENTRY] = (HEADER_DIR / "LICENSE.txt").read_text(encoding="utf-8")
    return md, files


def build_fmu(cfg: Config, out: Path | str, *, fmi: int = 2, numeric_type: str | None = None,
              binary: bool = True, cc: str | None = None) -> FmuResult:
    """Make the FMU of ``cfg``'s variant and write it to ``out`` (a ``.fmu`` file), all or nothing.

    The same input gives the same bytes: the C is the rendered text, the ZIP has sorted entries
    and fixed timestamps, and the binary is built without paths or symbols that would differ.

    Returns
    -------
    FmuResult

    Raises
    ------
    FmuError
        ``out`` does not end in ``.fmu``, no compiler, a failed compile; nothing is written.
    codegen.base.files.OutputError
        ``out`` cannot be written; an existing file stays as it was.
    """
    out = Path(out)
    if out.suffix != ".fmu":
        raise FmuError(f"--out: an FMU's file name ends in .fmu (got {out})")
    check_output(out, folder=False)  # before the design and the compile
    md, files = fmu_files(cfg, fmi=fmi, numeric_type=numeric_type, binary=binary, cc=cc)
    blob = fmu_archive(files)
    write_files_atomic({out: blob})
    entries = tuple(sorted(files))
    return FmuResult(path=out, interface=md, entries=entries,
                     binary=next((e for e in entries if e.startswith("binaries/")), None), size=len(blob))
