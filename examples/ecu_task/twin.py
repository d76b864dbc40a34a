"""Python twin of examples/ecu_task (main.c + ecu_task.c + can/dq250_can.c), bit for bit.

The same plant (the paper's ARX model (11) in double, same operation order), the same LCG
network, the sensor's and the valve driver's frames through :mod:`codegen.network.can_frames` (the
arithmetic of the cantools-generated C), the ECU task's receiver, and the controller's twin
(:func:`verify.binding.twin.make_twin`, i.e. :class:`codegen.law.gpc.GpcController`).

    python examples/ecu_task/twin.py                         # print the twin's trace
    python examples/ecu_task/twin.py --exe build/ecu_task    # run the C, compare every tick

``--exe`` exits 0 when every tick's y, u, applied voltage, status and delay are equal bit for
bit, and 1 naming the first tick and field that differ.
"""

from __future__ import annotations

import argparse
import struct
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from codegen.network.can_frames import DEFAULT_DBC, LoopFrames, f32_of_decimal, load_loop_frames
from codegen.base.config import Config, load_config
from verify.binding.twin import REAL, UINT, make_twin

__all__ = ["TICKS", "Tick", "EcuLoopTwin", "run_c", "first_mismatch", "main"]

# The constants of main.c.
TICKS = 3000
SEGMENT = 1000
SETPOINTS = ("0.01", "0.015", "0.01")  # main.c's float literals (0.01f, ...)
MAX_DELAY = 6
LOSS_ONE_IN = 10
SLOTS = 8
SEED = 12345
U16_MAX = 0xFFFF

FIELDS = ("y", "u", "applied", "status", "delay")


@dataclass(frozen=True)
class Tick:
    """One trace line: ``T k <y bits> <u bits> <applied bits> <status> <delay>``."""

    k: int
    y: int
    u: int
    applied: int
    status: int
    delay: int

    def line(self, real_hex_digits: int) -> str:
        return (f"T {self.k} {self.y:016x} {self.u:0{real_hex_digits}x} {self.applied:08x} "
                f"{self.status} {self.delay}")


class _Lcg:
    def __init__(self, seed: int):
        self.s = seed

    def __call__(self) -> int:
        self.s = (self.s * 1664525 + 1013904223) & 0xFFFFFFFF
        return self.s >> 8


def _bits64(x: float) -> int:
    return struct.unpack("<Q", struct.pack("<d", x))[0]


def _bits32(x: np.float32) -> int:
    return int(np.asarray(x, dtype=np.float32).view(np.uint32))


class EcuLoopTwin:
    """The closed loop of main.c for the config's controller and the DBC's frames.

    ``decode_y``, ``age`` and ``encode_u`` are the ECU task's frame steps, methods so that a
    test can put the same fault into the twin as into the C.
    """

    def __init__(self, cfg: Config, frames: LoopFrames, ticks: int = TICKS):
        self.cfg, self.frames, self.ticks = cfg, frames, ticks
        self.numeric_type = cfg.codegen.numeric_type
        self.ctrl = make_twin(cfg, cfg.codegen.method, self.numeric_type)
        self.ctrl.reset()  # the C's init: reset to the design's operating point
        self.setpoints = [f32_of_decimal(s) for s in SETPOINTS]

    # --- the ECU task's receiver (ecu_task.c) ---
    def decode_y(self, raw: int):
        return self.frames.y.decode(raw)

    def age(self, now8: int, index: int) -> int:
        return (now8 - index) & 0xFF

    def encode_u(self, u) -> int:
        """``encode((float)task->last.u)``: the controller's real rounded to float first."""
        return self.frames.u.encode(np.float32(u))

    def _send(self, ring: list[list[bytes]], k: int, data: bytes, lcg: _Lcg) -> None:
        if lcg() % LOSS_ONE_IN != 0:
            ring[(k + lcg() % (MAX_DELAY + 1)) % SLOTS].append(data)

    def run(self) -> list[Tick]:
        f = self.frames
        sensor, cmd = f.sensor, f.actuator
        y_sig, y_idx, u_sig, u_idx = f.y.name, f.sensor_index.name, f.u.name, f.actuator_index.name
        real, uint = REAL[self.numeric_type], UINT[self.numeric_type]
        lcg = _Lcg(SEED)
        to_ecu: list[list[bytes]] = [[] for _ in range(SLOTS)]
        to_valve: list[list[bytes]] = [[] for _ in range(SLOTS)]
        y1 = y2 = u1 = u2 = 0.0
        held_y, held_age, have = real(0), 0, False  # ecu_task_t
        v_u, v_age, v_have = np.float32(0), 0, False  # valve_t
        out = []
        for k in range(self.ticks):
            y = 1.781 * y1 - 0.8039 * y2 + 3.312e-5 * u1 + 1.22e-4 * u2
            y2, y1 = y1, y
            # sensor
            yf = np.float32(y)
            if f.y.in_phys_range(yf):  # else no frame (main.c counts it and fails the run)
                self._send(to_ecu, k, sensor.pack({y_sig: f.y.encode(yf), y_idx: k & 0xFF}), lcg)
            # ECU task
            r = self.setpoints[k // SEGMENT]
            held_age = min(held_age + 1, U16_MAX)
            fresh = False
            now8 = k & 0xFF
            for data in to_ecu[k % SLOTS]:  # every frame main.c delivers is a CLUTCH_SENSOR frame of 4 bytes
                raw = sensor.unpack(data)
                a = self.age(now8, raw[y_idx])
                if not have or a < held_age:
                    held_y, held_age, have, fresh = real(self.decode_y(raw[y_sig])), a, True, True
            to_ecu[k % SLOTS] = []
            u = self.ctrl.step(held_y, held_age, fresh, r)
            self._send(to_valve, k, cmd.pack({u_sig: self.encode_u(u), u_idx: k & 0xFF}), lcg)
            # valve driver
            v_age = min(v_age + 1, U16_MAX)
            for data in to_valve[k % SLOTS]:
                raw = cmd.unpack(data)
                a = (now8 - raw[u_idx]) & 0xFF
                if not v_have or a < v_age:
                    v_u, v_age, v_have = f.u.decode(raw[u_sig]), a, True
            to_valve[k % SLOTS] = []
            applied = v_u if v_have else np.float32(0)
            u2, u1 = u1, float(applied)
            out.append(Tick(k, _bits64(y), int(np.asarray(u, dtype=real).view(uint)), _bits32(applied),
                            int(self.ctrl.out_status), int(self.ctrl.active_delay)))
        return out


def run_c(exe: str | Path) -> list[Tick]:
    """Run ``exe --trace`` and parse its tick lines (its exit status is not judged here)."""
    proc = subprocess.run([str(exe), "--trace"], capture_output=True, text=True, timeout=120)
    ticks = []
    for line in proc.stdout.splitlines():
        if line.startswith("T "):
            k, y, u, applied, status, delay = line.split()[1:]
            ticks.append(Tick(int(k), int(y, 16), int(u, 16), int(applied, 16), int(status), int(delay)))
    return ticks


def first_mismatch(c: list[Tick], twin: list[Tick]) -> tuple[int, str, int, int] | None:
    """(tick, field, C value, twin value) of the first difference, or None; a missing tick is field ``"tick"``."""
    for a, b in zip(c, twin):
        for name in ("k", *FIELDS):
            if getattr(a, name) != getattr(b, name):
                return a.k, name, getattr(a, name), getattr(b, name)
    if len(c) != len(twin):
        n = min(len(c), len(twin))
        return n, "tick", len(c), len(twin)
    return None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", type=Path, default=Path("configs/dq250.toml"),
                   help="the config generated_c/ was built from (default: configs/dq250.toml)")
    p.add_argument("--dbc", type=Path, default=DEFAULT_DBC, help="the DBC can/ was generated from")
    p.add_argument("--exe", type=Path, default=None, help="the host build of the example: compare with it")
    args = p.parse_args(argv)
    root = Path(__file__).resolve().parents[2]
    cfg_path = args.config if args.config.exists() else root / args.config
    dbc = args.dbc if args.dbc.exists() else root / args.dbc
    cfg = load_config(cfg_path)
    frames = load_loop_frames(dbc, y_unit=cfg.model.y_unit, u_unit=cfg.model.u_unit,
                              u_range=(cfg.actuator.u_min, cfg.actuator.u_max))
    twin = EcuLoopTwin(cfg, frames).run()
    if args.exe is None:
        digits = 8 if cfg.codegen.numeric_type == "float32" else 16
        sys.stdout.write("".join(t.line(digits) + "\n" for t in twin))
        return 0
    c = run_c(args.exe)
    bad = first_mismatch(c, twin)
    if bad is None:
        print(f"bit-exact: {len(c)} ticks of y, u, applied voltage, status and delay ({args.exe} vs the twin)")
        return 0
    k, name, cv, tv = bad
    print(f"MISMATCH at tick {k}: {name}: C {cv:#x}, twin {tv:#x}")
    return 1


if __name__ == "__main__":
    sys.exit(main())
