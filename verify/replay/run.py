"""``codegen verify --log`` as one library call: :func:`check_log` reads the log, replays it, compares and diagnoses."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from codegen.base.config import Config

from verify.binding.cbuild import DEFAULT_BUILD_ROOT, build_module
from verify.binding.twin import CBinding, CVariant, VerifyError, detect_variants, interface_problems, make_twin
from verify.replay.check import CLogStepper, Diagnosis, TwinStepper, diagnose, differing, replay
from verify.replay.log import ControllerLog, read_log

__all__ = ["Replayed", "LogCheck", "choose_variant", "check_log"]


@dataclass(frozen=True)
class Replayed:
    """One controller's replay of the log: its u and status per row, the differing rows, the diagnosis."""

    name: str
    u: np.ndarray
    status: np.ndarray
    diff: np.ndarray
    diagnosis: Diagnosis
    seconds: float

    @property
    def n_diff(self) -> int:
        return int(np.count_nonzero(self.diff))

    @property
    def first(self) -> int | None:
        rows = np.flatnonzero(self.diff)
        return int(rows[0]) if rows.size else None


@dataclass(frozen=True)
class LogCheck:
    """The result of :func:`check_log`: the log, the variant, the twin's replay and, with ``with_c``, the C's."""

    log: ControllerLog
    variant: CVariant
    config: str
    twin: Replayed
    c: Replayed | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.twin.n_diff == 0 and (self.c is None or self.c.n_diff == 0)

    @property
    def exit_status(self) -> int:
        return 0 if self.ok else 1


def choose_variant(cfg: Config, c_dir: Path | str) -> CVariant:
    """The variant of ``c_dir`` the log is checked against: the only one, or the one of the config's prefix."""
    variants = detect_variants(c_dir, cfg)
    if len(variants) == 1:
        return variants[0]
    mine = [v for v in variants if v.prefix == cfg.codegen.prefix]
    if len(mine) == 1:
        return mine[0]
    raise VerifyError(f"{c_dir}: {len(variants)} variants ({', '.join(v.prefix for v in variants)}); give --c-dir "
                      f"a folder of one, or build the config's prefix {cfg.codegen.prefix}")


def _replayed(name: str, stepper, log: ControllerLog, make_twin_stepper) -> Replayed:
    t0 = time.perf_counter()
    u, status = replay(stepper, log)
    seconds = time.perf_counter() - t0
    diff = differing(log, u, status)
    return Replayed(name, u, status, diff, diagnose(log, u, status, diff, make_twin_stepper), seconds)


def check_log(cfg: Config, log_path: Path | str, c_dir: Path | str = "generated_c", *,
              mapping: dict[str, str] | None = None, with_c: bool = False,
              build_root: Path | str = DEFAULT_BUILD_ROOT) -> LogCheck:
    """Check an ECU's log of the controller against the config's design, bit for bit.

    Parameters
    ----------
    cfg : Config
        The design the ECU should run.
    log_path : path
        CSV or MDF4 log (see :func:`verify.replay.log.read_log`).
    c_dir : path
        Folder of the generated C: its variant (prefix, method, real type) is what the twin is built for.
    mapping : dict, optional
        Log name -> column/channel name.
    with_c : bool
        Also replay the log through the generated C (cffi).
    build_root : path
        The cffi build cache.

    Returns
    -------
    LogCheck
        ``exit_status`` 0 when every row agrees, else 1.

    Raises
    ------
    verify.replay.log.LogError
        A bad log (``FILE: reason``).
    VerifyError
        No or several variants in ``c_dir``, C that does not build.
    """
    variant = choose_variant(cfg, c_dir)
    log = read_log(log_path, variant.numeric_type, mapping)
    notes = list(variant.notes) + interface_problems(variant, cfg)

    def make_twin_stepper():
        return TwinStepper(make_twin(cfg, variant.method, variant.numeric_type))

    twin = _replayed("twin", make_twin_stepper(), log, make_twin_stepper)
    c = None
    if with_c:
        module = build_module(variant.c_dir, prefixes=[variant.prefix], build_root=build_root)
        c = _replayed("C", CLogStepper(CBinding(module, variant.prefix, variant.numeric_type)), log,
                      make_twin_stepper)
    return LogCheck(log, variant, str(cfg.source), twin, c, notes)
