"""codegen fmu (codegen.emit.fmu) and verify.sil.fmu: the FMU validated and stepped by the real FMPy, bit for bit the SIL."""

from __future__ import annotations

import dataclasses
import hashlib
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from tools import have_tool, need_tool

from codegen.base.config import load_config
from codegen.cli import main
from codegen.emit.build import render_files
from codegen.emit.fmu.build import build_fmu, fmu_files
from codegen.emit.fmu.host import BUILD_FLAGS, HEADER_DIR, compile_binary
from codegen.emit.fmu.package import ZIP_DATE, fmu_archive
from verify.binding.cbuild import STRICT_FLAGS, build_module
from verify.binding.twin import CBinding, detect_variants, make_twin
from verify.sil.fmu import FmuStepper, compare_fmu_sil, run_fmu_loop
from verify.sil.loop import make_plant, run_sil
from verify.sil.scenarios import default_scenarios

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "dq250.toml"
VARIANTS = [(2, "float32"), (3, "float32"), (2, "fixed"), (3, "fixed")]


def need_fmpy():
    """FMPy itself: a failure under CI=true when it is missing, else a skip (as tools.need_tool)."""
    try:
        import fmpy  # noqa: F401
    except ImportError:
        if os.environ.get("CI") == "true":
            pytest.fail("fmpy is required under CI=true but is not installed")
        pytest.skip("fmpy is not installed")


def _config(nt: str):
    cfg = load_config(PAPER)
    return dataclasses.replace(cfg, codegen=dataclasses.replace(cfg.codegen, numeric_type=nt))


def _entries(path: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as zf:
        return {n: zf.read(n) for n in zf.namelist()}


class Built:
    """One variant's FMU and the SIL binding of the C inside it."""

    def __init__(self, tmp: Path, fmi: int, nt: str):
        self.fmi, self.nt, self.cfg = fmi, nt, _config(nt)
        self.tmp = tmp
        self.path = build_fmu(self.cfg, tmp / f"gpc{fmi}_{nt}.fmu", fmi=fmi).path
        self.files = _entries(self.path)
        c_dir = tmp / "c"
        c_dir.mkdir()
        for name, blob in self.files.items():
            if re.fullmatch(r"sources/clutch_gpc(_tables)?\.[ch]", name):
                (c_dir / name.removeprefix("sources/")).write_bytes(blob)
        v = detect_variants(c_dir, self.cfg)[0]
        self.variant = v
        self.binding = CBinding(build_module(c_dir, build_root=tmp / "cffi"), v.prefix, v.numeric_type)
        self.real = np.float32 if nt == "float32" else np.float64
        self._n = 0

    def twin(self):
        return make_twin(self.cfg, self.variant.method, self.variant.numeric_type)

    def frac_u(self) -> int | None:
        return self.twin().fmt.u.frac if self.nt == "fixed" else None

    def sil(self, sc):
        m = self.cfg.model
        return run_sil(self.binding, self.twin(), make_plant(self.cfg), sc, u0=m.u0, y0=m.y0)

    def fmu_loop(self, sc, path: Path | None = None):
        self._n += 1
        return run_fmu_loop(path or self.path, self.tmp / f"unzip{self._n}", self.cfg, sc, real=self.real)

    def stepper(self, path: Path | None = None) -> FmuStepper:
        self._n += 1
        return FmuStepper(path or self.path, self.tmp / f"unzip{self._n}")


@pytest.fixture(scope="module", params=VARIANTS, ids=[f"fmi{f}-{t}" for f, t in VARIANTS])
def built(request, tmp_path_factory):
    need_tool("cc")
    need_fmpy()
    fmi, nt = request.param
    return Built(tmp_path_factory.mktemp(f"fmu{fmi}{nt}"), fmi, nt)


@pytest.fixture(scope="module")
def scenarios():
    """Setpoint steps over a delaying network, and the faults (NaN, inf, huge y; NaN r; tau beyond the table)."""
    return default_scenarios(load_config(PAPER), only=("step_up", "faults"))


# --- the files ----------------------------------------------------------------------------------

def test_fmpy_validates_the_fmu_clean(built):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(built.path)) == []


def test_the_model_description_states_units_causality_experiment_and_the_design(built):
    from fmpy import read_model_description

    md = read_model_description(str(built.path), validate=True)
    assert md.fmiVersion == f"{built.fmi}.0"
    cs = md.coSimulation
    assert cs.modelIdentifier == "clutch_gpc" and not cs.canHandleVariableCommunicationStepSize
    assert float(md.defaultExperiment.stepSize) == built.cfg.T and float(md.defaultExperiment.startTime) == 0.0
    v = {x.name: x for x in md.modelVariables}
    real = "Real" if built.fmi == 2 else ("Float32" if built.nt == "float32" else "Float64")
    want = {  # name: (causality, variability, type, unit)
        "y": ("input", "discrete", real, "m"), "r": ("input", "discrete", real, "m"),
        "tau": ("input", "discrete", "Integer" if built.fmi == 2 else "UInt16", None),
        "new_measurement": ("input", "discrete", "Boolean", None), "reset": ("input", "discrete", "Boolean", None),
        "u0": ("parameter", "tunable", real, "V"), "y0": ("parameter", "tunable", real, "m"),
        "u": ("output", "discrete", real, "V"),
        "status": ("output", "discrete", "Integer" if built.fmi == 2 else "UInt32", None),
        "row": ("output", "discrete", "Integer" if built.fmi == 2 else "UInt32", None),
    }
    for name, (causality, variability, kind, unit) in want.items():
        assert (v[name].causality, v[name].variability, v[name].type, v[name].unit) == (causality, variability, kind,
                                                                                         unit), name
    assert {u.name for u in md.unitDefinitions} >= {"m", "V"}
    assert sorted(o.variable.name for o in md.outputs) == ["row", "status", "u"]
    assert all(o.dependencies == [] for o in md.outputs)  # no direct feedthrough: a sampled controller
    header = built.files["sources/clutch_gpc.h"].decode()
    digest = re.search(r"design sha256:([0-9a-f]{64})", header).group(1)
    assert f"design sha256:{digest}" in md.description
    assert f"T = {built.cfg.T!r} s" in md.description
    if built.nt == "fixed":
        assert "CLUTCH_GPC_Y_TO_COUNTS" in md.description and "CLUTCH_GPC_U_FROM_COUNTS" in md.description
        assert "[m]" in md.description and "[V]" in md.description
    if built.fmi == 3:
        assert v["time"].causality == "independent"
        build = built.files["sources/buildDescription.xml"].decode()
        assert 'compilerOptions="-std=c99 -ffp-contract=off"' in build and 'language="C99"' in build


def test_the_fmu_carries_the_c_of_codegen_build_unchanged(built):
    rendered = render_files(built.cfg)  # what `codegen build` writes (generated_c/, generated_c/fixed/)
    for name, text in rendered.items():
        assert built.files[f"sources/{name}"] == text.encode(), name
    glue = f"sources/clutch_gpc_fmi{built.fmi}.c"
    assert sorted(built.files) == sorted([
        "modelDescription.xml", *(f"sources/{n}" for n in rendered), glue,
        *(["sources/buildDescription.xml"] if built.fmi == 3 else []),
        f"binaries/{'linux64' if built.fmi == 2 else 'x86_64-linux'}/clutch_gpc.so",
        "documentation/licenses/fmi-headers-LICENSE.txt"])
    assert b"2-Clause BSD License" in built.files["documentation/licenses/fmi-headers-LICENSE.txt"]


def test_the_committed_build_is_what_the_fmu_holds():
    """The shipped generated_c/_tables.c (float32) and generated_c/fixed/ are the FMU's tables, byte for byte."""
    for nt, folder in (("float32", ROOT / "generated_c"), ("fixed", ROOT / "generated_c" / "fixed")):
        _, files = fmu_files(_config(nt), fmi=2, binary=False)
        assert files["sources/clutch_gpc_tables.c"].encode() == (folder / "clutch_gpc_tables.c").read_bytes(), nt
        assert files["sources/clutch_gpc_tables.h"].encode() == (folder / "clutch_gpc_tables.h").read_bytes(), nt


def test_the_glue_compiles_without_a_warning_under_strict_flags(built):
    sources = {n.removeprefix("sources/"): b for n, b in built.files.items() if n.startswith("sources/")}
    compile_binary(sources, "clutch_gpc", built.fmi, extra_flags=STRICT_FLAGS)  # the generated C's own flags
    if have_tool("clang"):
        compile_binary(sources, "clutch_gpc", built.fmi, cc="clang", extra_flags=("-Werror",))


def test_the_fmi_headers_are_the_standards_as_fmpy_ships_them():
    need_fmpy()
    import fmpy

    theirs = Path(fmpy.__file__).parent / "c-code"
    ours = sorted(p.name for p in HEADER_DIR.glob("*.h"))
    assert ours == ["fmi2FunctionTypes.h", "fmi2Functions.h", "fmi2TypesPlatform.h", "fmi3FunctionTypes.h",
                    "fmi3Functions.h", "fmi3PlatformTypes.h"]
    for name in ours:
        assert (HEADER_DIR / name).read_bytes() == (theirs / name).read_bytes(), name
    assert "2-Clause BSD License" in (HEADER_DIR / "LICENSE.txt").read_text()


# --- closed loop through FMPy: bit for bit the SIL -----------------------------------------------

def test_fmpy_in_closed_loop_equals_the_sil_of_the_same_c_bit_for_bit(built, scenarios):
    for sc in scenarios:
        sil = built.sil(sc)
        assert sil.bit_exact, sc.name
        run = built.fmu_loop(sc)
        cmp = compare_fmu_sil(run, sil, built.frac_u())
        assert cmp.bit_exact, f"{sc.name}: {cmp.text()}"
        assert cmp.n == sc.n and run.u.size == sc.n
        if sc.name == "step_up":  # the loop did something: the command moved and the output followed
            assert np.ptp(run.u) > 0.1 and np.ptp(run.y) > 0.5 * np.ptp(sc.r)


def test_the_comparison_fails_on_a_one_ulp_change_of_an_output(built, scenarios):
    sc = scenarios[0]
    sil, run = built.sil(sc), built.fmu_loop(sc)
    k = int(np.flatnonzero(run.u != run.u[0])[5])
    bumped = dataclasses.replace(run, u=run.u.copy())
    bumped.u[k] = np.nextafter(bumped.u[k], np.inf)  # one ulp of binary64
    cmp = compare_fmu_sil(bumped, sil, built.frac_u())
    assert not cmp.bit_exact and cmp.first[:2] == (k, "u"), cmp.text()
    flipped = dataclasses.replace(run, states={"status": run.states["status"] ^ (1 << 4)})
    assert compare_fmu_sil(flipped, sil, built.frac_u()).first[:2] == (0, "status")


def _bump_table_entry(text: str, row: int, fixed: bool) -> str:
    """tables.c with S[0] of one row one unit in the last place larger (fixed point: one count).

    S[0] multiplies the newest measurement, which changes every sample; a coefficient of the
    setpoint could hide a one-ulp change in the rounding of a constant product.
    """
    pattern = re.compile(rf"\{{ /\* row {row}: d = \d+ \*/\n.*?\{{ /\* S \*/\n\s*([^,\s]+),", re.S)
    m = pattern.search(text)
    assert m, f"no S of row {row}"
    old = m.group(1)
    if fixed:
        new = str(int(old) + 1)
    else:
        value = np.float32(float.fromhex(old.rstrip("f")))
        new = float(np.nextafter(value, np.float32(np.inf))).hex() + "f"
    return text[:m.start(1)] + new + text[m.end(1):]


def test_the_comparison_fails_on_a_one_ulp_change_of_a_table_entry_in_the_fmus_c(built, scenarios):
    sc = scenarios[0]
    sil = built.sil(sc)
    row = int(sil.outputs["row"][-1])  # the row of the settled loop
    files = dict(built.files)
    key = "sources/clutch_gpc_tables.c"
    files[key] = _bump_table_entry(files[key].decode(), row, built.nt == "fixed").encode()
    assert files[key] != built.files[key]
    sources = {n.removeprefix("sources/"): b for n, b in files.items() if n.startswith("sources/")}
    lib, blob = compile_binary(sources, "clutch_gpc", built.fmi)
    files[lib] = blob
    faulty = built.tmp / "faulty.fmu"
    faulty.write_bytes(fmu_archive(files))
    cmp = compare_fmu_sil(built.fmu_loop(sc, faulty), sil, built.frac_u())
    assert not cmp.bit_exact and cmp.first[1] == "u", cmp.text()
    assert int(sil.outputs["row"][cmp.first[0]]) == row


# --- the standard's error handling -----------------------------------------------------------------

def _fmi_error(fn):
    from fmpy.fmi1 import FMICallException

    with pytest.raises(FMICallException) as info:
        fn()
    assert info.value.status == 3, info.value  # fmi2Error / fmi3Error
    return info.value


def test_a_step_size_other_than_T_is_an_error_and_the_fmu_stays_readable(built):
    T = built.cfg.T
    for h in (T / 2, 2 * T, 0.0, -T, float("nan")):
        s = built.stepper()
        s.instantiate()
        s.initialize()
        _fmi_error(lambda: s.fmu.doStep(0.0, h))
        assert "communication step size is not the controller's sample time" in s.log.text()
        assert s.get("u") == 0.0  # still readable for diagnosis
        _fmi_error(lambda: s.fmu.doStep(0.0, T))  # the error state: no more steps
        s.fmu.reset()  # fmi2Reset / fmi3Reset leave the error state
        s.initialize()
        s.fmu.doStep(0.0, T)
        s.fmu.freeInstance()


def test_calls_out_of_order_are_errors(built):
    T = built.cfg.T
    cases = {
        "doStep before initialization": lambda s: s.fmu.doStep(0.0, T),
        "a skipped sample": lambda s: (s.initialize(), s.fmu.doStep(0.0, T), s.fmu.doStep(2 * T, T)),
        "a repeated sample": lambda s: (s.initialize(), s.fmu.doStep(0.0, T), s.fmu.doStep(0.0, T)),
        "doStep after terminate": lambda s: (s.initialize(), s.fmu.terminate(), s.fmu.doStep(0.0, T)),
        "initialization twice": lambda s: (s.initialize(), s.initialize()),
        "get before initialization": lambda s: s.get("u"),
        "an output set": lambda s: (s.initialize(), s.set(u=1.0)),
    }
    for what, call in cases.items():
        s = built.stepper()
        s.instantiate()
        _fmi_error(lambda: call(s))
        assert "out of order" in s.log.text() or "cannot be set" in s.log.text() or "next sample" in s.log.text(), what
        s.fmu.freeInstance()


def test_a_missing_input_is_an_error_and_an_unset_input_holds_its_start_value(built):
    from ctypes import c_uint

    s = built.stepper()
    s.instantiate()
    s.initialize()
    real = "Real" if built.fmi == 2 else ("Float32" if built.nt == "float32" else "Float64")
    setter = getattr(s.fmu, "setReal" if built.fmi == 2 else f"set{real}")
    _fmi_error(lambda: setter([99], [0.0]))  # no variable has value reference 99
    assert "no " in s.log.text() and "value reference 99" in s.log.text()
    s.fmu.freeInstance()
    if built.fmi == 2:
        s = built.stepper()
        s.instantiate()
        s.initialize()
        # A value array that is not there (NULL) for one value reference: an error, not a crash.
        _fmi_error(lambda: s.fmu.fmi2SetReal(s.fmu.component, (c_uint * 1)(1), 1, None))
        assert "NULL array" in s.log.text()
        s.fmu.freeInstance()
        s = built.stepper()
        s.instantiate()
        _fmi_error(lambda: s.set(tau=70000))  # tau is a uint16_t in the C
        assert "outside 0..65535" in s.log.text()
        s.fmu.freeInstance()
    # Never set: the inputs keep their start values (y = r = y0, no new frame), which the step sees.
    s = built.stepper()
    s.start()
    for k in range(3):
        s.fmu.doStep(k * built.cfg.T, built.cfg.T)
    assert s.get("u") == 0.0 and int(s.get("status")) & 2  # MEASUREMENT_MISSING


def test_reset_and_the_fmu_state_round_trip(built):
    T = built.cfg.T
    s = built.stepper()
    s.start()
    drive = [(0.01 * (k > 10), k % 3, k % 2 == 0, 0.01) for k in range(60)]

    def steps(from_k, to_k):
        out = []
        for k in range(from_k, to_k):
            y, tau, new, r = drive[k]
            s.set(y=y, r=r, tau=tau, new_measurement=new)
            s.fmu.doStep(k * T, T)
            out.append((s.get("u"), int(s.get("status")), int(s.get("row"))))
        return out

    steps(0, 20)
    state = s.fmu.getFMUState() if built.fmi == 3 else s.fmu.getFMUstate()
    first = steps(20, 40)
    if built.fmi == 3:
        s.fmu.setFMUState(state)
        blob = s.fmu.serializeFMUState(state)
        s.fmu.setFMUState(s.fmu.deserializeFMUState(blob))
    else:
        s.fmu.setFMUstate(state)
        blob = s.fmu.serializeFMUstate(state)
        s.fmu.setFMUstate(s.fmu.deSerializeFMUstate(blob))
    assert steps(20, 40) == first  # the controller's state came back exactly
    # reset = true at a step: the step after a reset to (u0, y0), as the first step of a fresh start.
    s.set(reset=True)
    again = steps(40, 41)[0]
    s.set(reset=False)
    fresh = built.stepper()
    fresh.start()
    y, tau, new, r = drive[40]
    fresh.set(y=y, r=r, tau=tau, new_measurement=new)
    fresh.fmu.doStep(0.0, T)
    assert again == (fresh.get("u"), int(fresh.get("status")), int(fresh.get("row")))
    s.finish()
    fresh.finish()


# --- the binary, the command ---------------------------------------------------------------------

def test_the_binary_loads_from_an_empty_folder_and_needs_only_libc(built, tmp_path):
    from elftools.elf.dynamic import DynamicSection
    from elftools.elf.elffile import ELFFile

    lib = next(n for n in built.files if n.startswith("binaries/"))
    with (tmp_path / "lib.so").open("wb") as fh:
        fh.write(built.files[lib])
    with (tmp_path / "lib.so").open("rb") as fh:
        elf = ELFFile(fh)
        dyn = next(s for s in elf.iter_sections() if isinstance(s, DynamicSection))
        needed = sorted(t.needed for t in dyn.iter_tags() if t.entry.d_tag == "DT_NEEDED")
        exported = {sym.name for sym in elf.get_section_by_name(".dynsym").iter_symbols()
                    if sym["st_shndx"] != "SHN_UNDEF" and sym.name}
    assert needed == ["libc.so.6"]
    assert exported and all(n.startswith(f"fmi{built.fmi}") for n in exported), sorted(exported)[:5]
    empty = tmp_path / "empty"
    empty.mkdir()
    shutil.copy(built.path, empty / "gpc.fmu")
    code = ("from fmpy import simulate_fmu; r = simulate_fmu('gpc.fmu'); "
            "print(len(r), float(r['u'][-1]), int(r['status'][-1]))")
    proc = subprocess.run([sys.executable, "-c", code], cwd=empty, capture_output=True, text=True, timeout=120,
                          env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"})
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.split() == ["1001", "0.0", "2"]  # the default experiment, 1000 steps of T
    assert sorted(p.name for p in empty.iterdir()) == ["gpc.fmu"]  # FMPy extracted elsewhere


def test_the_source_fmu_builds_with_fmpys_cmake_project_to_the_same_bits(built, scenarios, tmp_path):
    need_tool("cmake")  # FMPy's build runs CMake (the cmake wheel comes with fmpy)
    from fmpy import extract

    src = build_fmu(built.cfg, tmp_path / "src.fmu", fmi=built.fmi, binary=False)
    assert src.binary is None and not any(n.startswith("binaries/") for n in src.entries)
    unzipped = Path(extract(str(src.path), str(tmp_path / "unzipped")))
    proc = subprocess.run([sys.executable, "-c", "import sys; from fmpy.build import build_platform_binary; "
                           "build_platform_binary(sys.argv[1])", str(unzipped)], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    files = {p.relative_to(unzipped).as_posix(): p.read_bytes() for p in unzipped.rglob("*") if p.is_file()}
    assert any(n.startswith("binaries/") for n in files)
    (tmp_path / "theirs.fmu").write_bytes(fmu_archive(files))
    sc = scenarios[0]
    cmp = compare_fmu_sil(built.fmu_loop(sc, tmp_path / "theirs.fmu"), built.sil(sc), built.frac_u())
    assert cmp.bit_exact, cmp.text()


def test_the_fmu_is_byte_identical_from_run_to_run(tmp_path):
    need_tool("cc")
    a, b = tmp_path / "a.fmu", tmp_path / "b.fmu"
    for fmi in ("2", "3"):
        assert main(["fmu", "--config", str(PAPER), "--fmi", fmi, "--out", str(a)]) == 0
        assert main(["fmu", "--config", str(PAPER), "--fmi", fmi, "--out", str(b)]) == 0
        assert a.read_bytes() == b.read_bytes()
        with zipfile.ZipFile(a) as zf:
            infos = zf.infolist()
        assert [i.filename for i in infos] == sorted(i.filename for i in infos)
        assert {i.date_time for i in infos} == {ZIP_DATE}
        assert "-s" in BUILD_FLAGS and "-ffp-contract=off" in BUILD_FLAGS


def test_the_command_prints_what_it_wrote_and_fails_in_one_line_writing_nothing(tmp_path, capsys):
    need_tool("cc")
    out = tmp_path / "gpc.fmu"
    assert main(["fmu", "--config", str(PAPER), "--out", str(out)]) == 0
    said = capsys.readouterr().out
    assert said.startswith(f"wrote {out}: FMI 2.0 co-simulation, clutch_gpc (gain_scheduled, float32), T = 0.001 s")
    assert "binaries/linux64/clutch_gpc.so" in said
    before = hashlib.sha256(out.read_bytes()).hexdigest()
    (tmp_path / "d.fmu").mkdir()
    bad = [
        (["--out", str(tmp_path / "gpc.zip")], "ends in .fmu"),
        (["--fmi", "4"], "invalid choice: 4"),
        (["--out", str(tmp_path / "d.fmu")], "is a folder"),
    ]
    for args, says in bad:
        try:
            status = main(["fmu", "--config", str(PAPER), *args])
        except SystemExit as exc:  # argparse's own errors exit, in the tool's one-line form
            status = exc.code
        assert status == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("codegen: error: ") and says in err, err
    old = os.environ.get("CC")
    os.environ["CC"] = "no-such-compiler"
    try:
        assert main(["fmu", "--config", str(PAPER), "--out", str(out), "--fmi", "3"]) == 2
    finally:
        if old is None:
            del os.environ["CC"]
        else:
            os.environ["CC"] = old
    err = capsys.readouterr().err
    assert "no C compiler: no-such-compiler is not on PATH" in err and err.count("\n") == 1
    assert hashlib.sha256(out.read_bytes()).hexdigest() == before  # the old file stays
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.fmu", "gpc.fmu"]  # no partial or temporary file
    assert main(["fmu", "--config", str(PAPER), "--out", str(tmp_path / "s.fmu"), "--no-binary"]) == 0
    assert "sources only (no binary)" in capsys.readouterr().out
    assert not any(n.startswith("binaries/") for n in _entries(tmp_path / "s.fmu"))


def test_the_docs_figure_is_made_through_fmpy_and_regenerates_byte_for_byte(tmp_path):
    import importlib.util

    import matplotlib

    need_tool("cc")
    need_fmpy()
    spec = importlib.util.spec_from_file_location("fmu_closed_loop", ROOT / "examples" / "fmu_closed_loop.py")
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    cfg, fmu, sc, loop, cmp = example.run(tmp_path)
    assert cmp.bit_exact and cmp.n == sc.n == 2000, cmp.text()
    png = example.figure(cfg, fmu, sc, loop, cmp)
    assert png == example.figure(cfg, fmu, sc, loop, cmp)  # the same run draws the same bytes
    if matplotlib.__version__ != example.MATPLOTLIB:
        pytest.skip(f"the committed figure was drawn with matplotlib {example.MATPLOTLIB}")
    assert png == (ROOT / "docs" / "img" / "fmu_closed_loop.png").read_bytes(), "rerun python examples/fmu_closed_loop.py"


def test_the_identified_buffered_design_on_the_physical_plant_is_bit_for_bit_the_sil(tmp_path):
    """Another method (the buffered receiver), an operating point off zero (start values rounded to
    float32 once) and the physical simulator as the plant."""
    need_tool("cc")
    need_fmpy()
    cfg = load_config(ROOT / "configs" / "dq250_identified.toml")
    assert cfg.codegen.method == "buffered" and cfg.model.source == "identified" and cfg.model.y0 != 0.0
    fmu = build_fmu(cfg, tmp_path / "ident.fmu", fmi=2).path
    c_dir = tmp_path / "c"
    c_dir.mkdir()
    for name, blob in _entries(fmu).items():
        if re.fullmatch(r"sources/clutch_gpc(_tables)?\.[ch]", name):
            (c_dir / name.removeprefix("sources/")).write_bytes(blob)
    v = detect_variants(c_dir, cfg)[0]
    b = CBinding(build_module(c_dir, build_root=tmp_path / "cffi"), v.prefix, v.numeric_type)
    sc = default_scenarios(cfg, only=("step_up",))[0]
    sil = run_sil(b, make_twin(cfg, v.method, v.numeric_type), make_plant(cfg), sc, u0=cfg.model.u0, y0=cfg.model.y0)
    cmp = compare_fmu_sil(run_fmu_loop(fmu, tmp_path / "unzipped", cfg, sc, real=np.float32), sil)
    assert sil.bit_exact and cmp.bit_exact, cmp.text()


def test_instantiation_refuses_another_build_or_interface_type_and_says_why(built):
    s = built.stepper()
    s.md.guid = "{00000000-0000-0000-0000-000000000000}"  # the modelDescription of another build
    with pytest.raises(Exception, match="instantiate"):
        s.instantiate()
    assert "is not this FMU's" in s.log.text()
    if built.fmi == 3:
        from fmpy.fmi3 import FMU3Model, FMU3Slave

        s = built.stepper()
        fmu = FMU3Slave(guid=s.md.guid, unzipDirectory=s.unzip_dir, modelIdentifier="clutch_gpc", instanceName="x")
        messages = []
        with pytest.raises(Exception, match="instantiate"):
            fmu.instantiate(eventModeUsed=True, logMessage=lambda env, st, cat, msg: messages.append(msg.decode()))
        assert any("no event mode" in m for m in messages)
        model = FMU3Model(guid=s.md.guid, unzipDirectory=s.unzip_dir, modelIdentifier="clutch_gpc", instanceName="x")
        with pytest.raises(Exception, match="instantiate"):
            model.instantiate(logMessage=lambda env, st, cat, msg: messages.append(msg.decode()))
        assert any("co-simulation only" in m for m in messages)
        # doStep's outputs: no event, no termination, no early return, the time reached.
        s = built.stepper()
        s.start()
        T = built.cfg.T
        assert s.fmu.doStep(0.0, T) == (False, False, False, T)
        assert s.fmu.doStep(T, T)[3] == 2 * T
        assert s.fmu.getFloat64([0]) == [2 * T]  # time
        s.finish()


def test_the_fmus_templates_and_headers_are_package_data_of_the_wheel():
    import fnmatch
    import tomllib

    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    for package, folder in (("codegen.emit.templates", ROOT / "templates"), ("codegen.emit.fmu", HEADER_DIR.parent)):
        files = [p.relative_to(folder).as_posix() for sub in ("fmu", "headers") for p in (folder / sub).glob("*")
                 if p.is_file()]
        assert files, folder
        for name in files:
            assert any(fnmatch.fnmatch(name, g) for g in data[package]), f"{package}: {name} is not in package-data"


def _counts_probe(sources: dict[str, str], glue: str, where: Path):
    """The glue's static fmu_counts, exported through a probe compiled with the FMU's own flags."""
    import ctypes

    files = {**sources, "glue.inc": glue,
             "probe.c": ('#include "glue.inc"\n'
                         '__attribute__((visibility("default"))) double probe_counts(double x, double scale, '
                         'double lo, double hi) { return fmu_counts(x, scale, lo, hi); }\n')}
    _, blob = compile_binary(files, "probe", 2)
    where.write_bytes(blob)
    probe = ctypes.CDLL(str(where)).probe_counts
    probe.restype = ctypes.c_double
    probe.argtypes = [ctypes.c_double] * 4
    return probe


def test_the_fixed_point_fmus_conversion_is_the_sils_sensor_model_on_every_edge(tmp_path):
    """fmu_counts of the glue against codegen.design.fixed_formats.sensor_counts: ties to even, the
    saturation at both ends of the word, NaN, infinities, subnormals and random values, bit for bit;
    and a glue that rounds ties up is caught."""
    import math

    from codegen.design.fixed_formats import sensor_counts
    from codegen.emit.fmu.build import fmu_sources

    need_tool("cc")
    _, sources = fmu_sources(_config("fixed"), fmi=2)
    glue = sources.pop("clutch_gpc_fmi2.c")
    tie = "(!(f < 0.5) && ((int64_t)t & 1) != 0)"
    assert glue.count(tie) == 1
    probe = _counts_probe(sources, glue, tmp_path / "probe.so")
    mutant = _counts_probe(sources, glue.replace(tie, "(!(f < 0.5))"), tmp_path / "mutant.so")
    fmt = make_twin(_config("fixed"), "gain_scheduled", "fixed").fmt
    word = fmt.word
    lo, hi = -(1 << (word - 1)), (1 << (word - 1)) - 1
    rng = np.random.default_rng(5)
    for frac in (fmt.y.frac, fmt.u.frac):
        lsb, scale = math.ldexp(1.0, -frac), math.ldexp(1.0, frac)
        xs = [math.nan, math.inf, -math.inf, 0.0, -0.0, 5e-324, -5e-324, 1e300, -1e300,
              hi * lsb, (hi + 0.5) * lsb, (hi - 0.5) * lsb, lo * lsb, (lo - 0.5) * lsb, (lo + 0.5) * lsb]
        ties = [(k + 0.5) * lsb for k in range(-6, 6)]  # to even
        xs += ties + list(rng.uniform(lo * lsb * 1.1, hi * lsb * 1.1, 2000)) + list(rng.normal(0.0, 300 * lsb, 2000))
        for x in xs:
            got = probe(x, scale, float(lo), float(hi))
            assert got == float(sensor_counts(float(x), frac, word)), (frac, x.hex() if x == x else x)
        assert any(mutant(x, scale, float(lo), float(hi)) != float(sensor_counts(x, frac, word)) for x in ties)
