"""The Cortex-M targets of the processor-in-the-loop runs: QEMU machine, compiler flags, memory map."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["TARGETS", "DEFAULT_TARGETS", "Target", "get_target"]


@dataclass(frozen=True)
class Target:
    """One core on one ``qemu-system-arm`` machine (QEMU 7.2's memory maps).

    Attributes
    ----------
    name : str
        Short name used in reports and cache keys (``"cortex-m4f"``).
    machine : str
        ``qemu-system-arm -M`` value.
    cpu_flags : tuple of str
        ``arm-none-eabi-gcc`` core, instruction-set and float ABI flags.
    fpu : str
        What the hardware computes: ``"fpv4-sp-d16"`` (float32 only: float64
        is libgcc's soft double), ``"fpv5-d16"`` (float32 and float64) or
        ``"none"`` (soft float: every real operation is a libgcc call).
    flash, ram : (int, int)
        (origin, length) in bytes of the code/read-only and the RAM region
        the linker script places the image in.
    """

    name: str
    machine: str
    cpu_flags: tuple[str, ...]
    fpu: str
    flash: tuple[int, int]
    ram: tuple[int, int]
    description: str = ""

    @property
    def hard_float(self) -> bool:
        """Whether the build has an FPU (startup.c enables it through CPACR)."""
        return self.fpu != "none"


_MPS2_FLASH = (0x00000000, 0x00400000)  # ZBT SSRAM1, 4 MiB (the vector table at 0)
_MPS2_RAM = (0x20000000, 0x00400000)    # ZBT SSRAM2/3, 4 MiB

TARGETS: dict[str, Target] = {t.name: t for t in (
    Target("cortex-m4f", "mps2-an386",
           ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"),
           "fpv4-sp-d16", _MPS2_FLASH, _MPS2_RAM, "MPS2 AN386, Cortex-M4 with single-precision FPU"),
    Target("cortex-m7", "mps2-an500",
           ("-mcpu=cortex-m7", "-mthumb", "-mfpu=fpv5-d16", "-mfloat-abi=hard"),
           "fpv5-d16", _MPS2_FLASH, _MPS2_RAM, "MPS2 AN500, Cortex-M7 with double-precision FPU"),
    Target("cortex-m3", "mps2-an385",
           ("-mcpu=cortex-m3", "-mthumb", "-mfloat-abi=soft"),
           "none", _MPS2_FLASH, _MPS2_RAM, "MPS2 AN385, Cortex-M3, soft float"),
    Target("cortex-m0", "microbit",
           ("-mcpu=cortex-m0", "-mthumb", "-mfloat-abi=soft"),
           "none", (0x00000000, 0x00040000), (0x20000000, 0x00004000),
           "BBC micro:bit (nRF51822), Cortex-M0, soft float, 256 KiB flash, 16 KiB RAM"),
)}

DEFAULT_TARGETS: tuple[str, ...] = tuple(TARGETS)


def get_target(target: Target | str) -> Target:
    """A :class:`Target` from itself, its name or its QEMU machine name.

    Raises
    ------
    ValueError
        On an unknown name.

    Examples
    --------
    >>> get_target("mps2-an386").name
    'cortex-m4f'
    """
    if isinstance(target, Target):
        return target
    if target in TARGETS:
        return TARGETS[target]
    for t in TARGETS.values():
        if t.machine == target:
            return t
    raise ValueError(f"unknown PIL target {target!r} (known: {', '.join(TARGETS)})")
