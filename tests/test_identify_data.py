"""codegen identify --data: recordings of the physical simulator as CSV and MDF4, clean, noisy and faulty."""

import dataclasses
import tomllib
from pathlib import Path

import numpy as np
import pytest

from codegen.base.config import load_config, parse_config
from codegen.base.config_toml import config_to_toml
from codegen.cli import main
from codegen.model import recording
from codegen.model.arx import fit_arx, prbs
from codegen.model.data_ident import DataIdentOptions, identify_from_recordings
from codegen.model.identification import identify_from_config
from codegen.model.plant import PlantModel
from codegen.model.simulator import Simulator

ROOT = Path(__file__).resolve().parents[1]
REST = 100  # samples at the operating point before the experiment: the default --op-window


@pytest.fixture(scope="module")
def cfg():
    # u0 and the amplitude are powers of two, so (u0 + du) - u0 == du exactly and the deviations a
    # recording gives are the very numbers identify fits.
    base = load_config(ROOT / "configs/dq250.toml")
    return dataclasses.replace(base, identification=dataclasses.replace(
        base.identification, u0=0.0625, amplitude=0.00390625))


@pytest.fixture(scope="module")
def config_file(cfg, tmp_path_factory):
    path = tmp_path_factory.mktemp("cfg") / "c.toml"
    path.write_text(config_to_toml(cfg))
    return path


def _experiment(cfg, seed: int, periods: int = 1):
    """identify's experiment (settle at u0, then u0 + PRBS), recorded with REST samples at rest first."""
    spec = cfg.identification
    plant = PlantModel(cfg.plant)
    length = (2 ** spec.prbs_bits - 1) * spec.bit_hold * periods
    settle = int(round(spec.settle_time / cfg.T))
    du = spec.amplitude * prbs(spec.prbs_bits, spec.bit_hold, length, seed=seed)
    u = np.concatenate([np.full(settle, spec.u0), spec.u0 + du])
    x_p = Simulator(plant, cfg.T).run(u, z0=plant.equilibrium(spec.u0)).x_p
    y = x_p[settle:-1]  # y(k) at the start of sample k, as identify takes it
    u_rec = np.concatenate([np.full(REST, spec.u0), u[settle:]])
    y_rec = np.concatenate([np.full(REST, y[0]), y])
    return np.arange(u_rec.size) * cfg.T, u_rec, y_rec


def _csv(path: Path, t, u, y, names=("t", "u", "y")) -> Path:
    rows = "\n".join(f"{a!r},{b!r},{c!r}" for a, b, c in zip(t.tolist(), u.tolist(), y.tolist()))
    path.write_text(",".join(names) + "\n" + rows + "\n")
    return path


def _mdf(path: Path, t, u, y) -> Path:
    from asammdf import MDF, Signal

    mdf = MDF(version="4.10")
    mdf.append([Signal(u, t, name="u", unit="V"), Signal(y, t, name="y", unit="m")], acq_name="bench")
    mdf.save(path, overwrite=True)
    mdf.close()
    return path


@pytest.fixture(scope="module")
def clean(cfg):
    return _experiment(cfg, 1), _experiment(cfg, cfg.identification.validation_seed)


@pytest.fixture(scope="module")
def noisy(cfg):
    t, u, y = _experiment(cfg, 1, periods=2)
    rng = np.random.default_rng(0)
    q = 1e-5  # m: the sensor's resolution
    y = np.round((y + rng.normal(0.0, 3e-5, y.size)) / q) * q  # 0.2 % of the std of y
    return t, u, y


def _run(tmp_path, config_file, *args):
    out, report = tmp_path / "ident.toml", tmp_path / "rep"
    code = main(["identify", "--config", str(config_file), "--out", str(out), "--report", str(report), *args])
    return code, out, report


def test_clean_recording_gives_identifys_model_exactly(cfg, config_file, clean, tmp_path, capsys):
    ref = identify_from_config(cfg)
    (t, u, y), (tv, uv, yv) = clean
    est = _csv(tmp_path / "est.csv", t, u, y)
    val = _mdf(tmp_path / "val.mf4", tv, uv, yv)
    code, out, report = _run(tmp_path, config_file, "--data", str(est), "--data", str(val), "--no-search")
    assert code == 0, capsys.readouterr().err
    written = parse_config(tomllib.loads(out.read_text()), source="ident.toml")
    A, B = ref.model.A, ref.model.B_design
    assert written.model.A == A and written.model.B == B  # bit for bit
    assert written.model.u0 == ref.u0 and written.model.y0 == ref.y0
    r = identify_from_recordings(DataIdentOptions(data=(str(est), str(val)), search=False,
                                                  orders=(3, 3, 1)), cfg.T)
    assert r.chosen.model == ref.model
    assert r.chosen.fit_validation == pytest.approx(ref.fit_validation, abs=1e-9)
    assert (report / "identify_report.md").is_file() and (report / "identify_validation.png").is_file()
    assert (report / "identify_residuals.png").is_file()


def test_search_on_a_noisy_quantised_recording(cfg, config_file, noisy, tmp_path, capsys):
    path = _csv(tmp_path / "noisy.csv", *noisy)
    code, out, report = _run(tmp_path, config_file, "--data", str(path))
    assert code == 0, capsys.readouterr().err
    r = identify_from_recordings(DataIdentOptions(data=(str(path),)), cfg.T)
    print(f"noisy recording: ARX{r.chosen.orders}, validation fit {r.chosen.fit_validation:.2f} %, "
          f"residual auto {r.residuals.auto_inside:.2f}, cross {r.residuals.cross_inside:.2f}")
    assert len(r.candidates) == 48
    assert r.chosen.fit_validation > 90.0
    assert r.chosen.fit_validation == max(c.fit_validation for c in r.candidates)
    text = (report / "identify_report.md").read_text()
    assert f"{r.chosen.fit_validation:.2f} % on validation data" in text
    # Deterministic: the same data give the same bytes.
    first = {p.name: p.read_bytes() for p in report.iterdir()}
    assert _run(tmp_path, config_file, "--data", str(path))[0] == 0
    assert {p.name: p.read_bytes() for p in report.iterdir()} == first


def test_fit_arx_equals_statsmodels_ols(noisy):
    sm = pytest.importorskip("statsmodels.api")
    t, u, y = noisy
    u, y = u[REST:] - u[0], y[REST:] - y[0]
    na, nb, nk = 3, 2, 2
    model = fit_arx(u, y, na, nb, nk)
    start = max(na, nk + nb - 1)
    cols = [-y[start - k:y.size - k] for k in range(1, na + 1)] + [u[start - nk - k:u.size - nk - k] for k in range(nb)]
    theta = sm.OLS(y[start:], np.column_stack(cols)).fit().params
    np.testing.assert_allclose(np.array(model.A[1:] + model.B), theta, rtol=1e-9, atol=0.0)


def test_clipped_sensor_is_a_warning(cfg, config_file, noisy, tmp_path, capsys):
    t, u, y = noisy
    path = _csv(tmp_path / "clip.csv", t, u, np.minimum(y, np.quantile(y, 0.9)))
    code, out, report = _run(tmp_path, config_file, "--data", str(path))
    err = capsys.readouterr().err
    assert code == 0, err
    assert "the sensor may be clipped" in err
    assert "the sensor may be clipped" in (report / "identify_report.md").read_text()


def _fault(tmp_path, config_file, capsys, path, *args):
    code, out, report = _run(tmp_path, config_file, "--data", str(path), *args)
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert not out.exists() and not report.exists()
    assert len(err.splitlines()) == 1
    return err.removeprefix("codegen: error: ")


def test_faults_are_one_line_errors(config_file, clean, tmp_path, capsys):
    t, u, y = clean[0]
    f = lambda name, tt=t, uu=u, yy=y, **kw: _csv(tmp_path / name, tt, uu, yy, **kw)  # noqa: E731
    y_nan = y.copy()
    y_nan[300:305] = np.nan
    p = f("nan.csv", yy=y_nan)
    assert _fault(tmp_path, config_file, capsys, p) == f"{p}: y: non-finite samples (NaN or inf) from index 300, a run of 5"
    t_jump = t.copy()
    t_jump[400:] += 0.004
    p = f("jump.csv", tt=t_jump)
    assert _fault(tmp_path, config_file, capsys, p) == f"{p}: t: a time-stamp jump of 0.005 s (> 1.5 T) at sample 400"
    t_back = t.copy()
    t_back[500] = t[498]
    p = f("back.csv", tt=t_back)
    assert _fault(tmp_path, config_file, capsys, p) == (
        f"{p}: t: time does not increase at sample 500 ({t[498]!r} s after {t[499]!r} s)")
    p = f("const.csv", uu=np.full(u.size, 0.0625))
    assert _fault(tmp_path, config_file, capsys, p) == f"{p}: u: the input is constant (0.0625): it excites nothing"
    p = f("names.csv", names=("time", "u", "y"))
    assert _fault(tmp_path, config_file, capsys, p) == f"{p}: no column named 't' (available: time, u, y)"
    p = f("short.csv", tt=t[:150], uu=u[:150], yy=y[:150])
    assert _fault(tmp_path, config_file, capsys, p) == (
        f"{p}: 0 estimation samples after the 100-sample operating-point window; the orders need at least 27")
    p = f("slow.csv", tt=2 * t)
    assert _fault(tmp_path, config_file, capsys, p) == (
        f"{p}: t: the sample time (median step) is 0.002 s, [sampling] T is 0.001 s; resample with --resample "
        "zoh|linear, or record at T")


def test_file_faults(config_file, clean, tmp_path, capsys, monkeypatch):
    t, u, y = clean[0]
    p = _csv(tmp_path / "ok.csv", t, u, y)
    assert _fault(tmp_path, config_file, capsys, p, "--y-channel", "pos") == (
        f"{p}: no column named 'pos' (available: t, u, y)")
    ragged = tmp_path / "ragged.csv"
    ragged.write_text("t,u,y\n0.0,0.1,0.2\n0.001,0.1\n")
    assert _fault(tmp_path, config_file, capsys, ragged) == (
        f"{ragged}: line 3: 2 fields, the header has 3 (columns of different lengths)")
    latin = tmp_path / "latin.csv"
    latin.write_bytes(b"t,u,y\n0.0,0.1,0.2 \xb5m\n")
    assert _fault(tmp_path, config_file, capsys, latin) == f"{latin}: line 2: not UTF-8 (byte 0xb5)"
    m = _mdf(tmp_path / "rec.mf4", t, u, y)
    assert _fault(tmp_path, config_file, capsys, m, "--u-channel", "volt") == (
        f"{m}: no channel named 'volt' (available: time, u, y)")
    monkeypatch.setattr(recording, "limit", lambda name: 1000)
    assert _fault(tmp_path, config_file, capsys, p) == f"{p}: larger than the 62 KiB limit for this kind of file"


def test_identification_data_table_reads_back(cfg):
    data = tomllib.loads(config_to_toml(cfg))
    data["identification"]["data"] = {"y": "x_p", "split": 0.7}
    again = parse_config(data)
    assert again.ident_data.y == "x_p" and again.ident_data.split == 0.7
    assert parse_config(tomllib.loads(config_to_toml(again))) == again
    assert "[identification.data]" not in config_to_toml(cfg)  # written only when set


def test_mdf_faults(config_file, clean, tmp_path, capsys, monkeypatch):
    from asammdf import MDF, Signal

    t, u, y = clean[0]
    ragged = tmp_path / "ragged.mf4"
    mdf = MDF(version="4.10")
    mdf.append([Signal(u, t, name="u")], acq_name="a")
    mdf.append([Signal(y[:-7], t[:-7], name="y")], acq_name="b")
    mdf.save(ragged, overwrite=True)
    mdf.close()
    assert _fault(tmp_path, config_file, capsys, ragged) == (
        f"{ragged}: channels of different lengths (t: {t.size}, u: {t.size}, y: {t.size - 7})")
    small = _mdf(tmp_path / "small.mf4", t[:1100], u[:1100], y[:1100])
    monkeypatch.setattr(recording, "limit", lambda name: 1000)
    assert _fault(tmp_path, config_file, capsys, small) == (
        f"{small}: 1,100 samples is over the limit of 1,000 samples (README, Limits)")


def test_detrend_removes_a_sensor_drift(cfg, noisy, tmp_path):
    t, u, y = noisy
    path = _csv(tmp_path / "drift.csv", t, u, y + 2e-4 * t)  # 0.2 mm/s of drift
    fits = [identify_from_recordings(DataIdentOptions(data=(str(path),), detrend=d), cfg.T).chosen.fit_validation
            for d in (False, True)]
    print(f"drifting recording: validation fit {fits[0]:.2f} % as is, {fits[1]:.2f} % detrended")
    assert fits[1] > fits[0] + 5.0


def test_trim_keeps_a_fault_outside_the_kept_samples_out(cfg, config_file, noisy, tmp_path, capsys):
    t, u, y = noisy
    bad = y.copy()
    bad[-50:-40] = np.nan  # a NaN run near the end of the recording
    path = _csv(tmp_path / "tail.csv", t, u, bad)
    assert "non-finite samples" in _fault(tmp_path, config_file, capsys, path)
    keep = t.size - 100
    code, out, report = _run(tmp_path, config_file, "--data", str(path), "--trim", f":{keep}")
    assert code == 0, capsys.readouterr().err
    trimmed = identify_from_recordings(DataIdentOptions(data=(str(path),), trim=(0, keep)), cfg.T)
    plain = identify_from_recordings(DataIdentOptions(data=(str(_csv(tmp_path / "cut.csv", t[:keep], u[:keep],
                                                                          y[:keep])),)), cfg.T)
    assert trimmed.chosen.model == plain.chosen.model  # trimming is cutting the file, nothing more
    assert f"samples 0 to {keep - 1} of each file kept" in (report / "identify_report.md").read_text()


def test_a_given_operating_point_replaces_the_window(cfg, noisy, tmp_path):
    t, u, y = noisy
    path = str(_csv(tmp_path / "op.csv", t, u, y))
    by_window = identify_from_recordings(DataIdentOptions(data=(path,)), cfg.T)
    op = (by_window.estimation.u0, by_window.estimation.y0)
    given = identify_from_recordings(DataIdentOptions(data=(path,), operating_point=op), cfg.T)
    assert (given.estimation.u0, given.estimation.y0) == op
    assert given.estimation.first == 0  # no samples set aside for the window
    assert given.estimation.u.size == by_window.estimation.u.size + 100


@pytest.mark.parametrize("args, message", [
    (("--trim", "5"), "--trim: must be FIRST:LAST sample indices, LAST may be empty (got '5')"),
    (("--trim", "x:10"), "--trim: must be FIRST:LAST sample indices, LAST may be empty (got 'x:10')"),
    (("--op", "0.1"), "--op: must be two finite numbers U0,Y0 (got '0.1')"),
    (("--op", "nan,0"), "--op: must be two finite numbers U0,Y0 (got 'nan,0')"),
    (("--split", "1.5"), "--split: must be in (0, 1) (got 1.5)"),
])
def test_bad_preprocessing_options_are_one_line_errors(config_file, noisy, tmp_path, capsys, args, message):
    path = _csv(tmp_path / "n.csv", *noisy)
    assert _fault(tmp_path, config_file, capsys, path, *args) == message


def test_a_trim_outside_the_recording_is_a_one_line_error(config_file, noisy, tmp_path, capsys):
    t, u, y = noisy
    path = _csv(tmp_path / "n.csv", t, u, y)
    err = _fault(tmp_path, config_file, capsys, path, "--trim", f"10:{t.size + 1}")
    assert err == f"{path}: --trim 10:{t.size + 1} is outside its {t.size} samples or empty"


def _fast(t, u, y):
    """The recording at twice the rate, each sample held for two of the new ones (t from 0 at T/2)."""
    return np.arange(2 * t.size) * ((t[1] - t[0]) / 2), np.repeat(u, 2), np.repeat(y, 2)


def test_resample_zoh_and_linear_on_a_small_recording():
    from codegen.model.resample import resample_recording

    rec = recording.Recording("r.csv", np.array([0.0, 0.4, 1.0, 1.7, 2.0]), np.array([0.0, 1.0, 2.0, 3.0, 4.0]),
                              np.array([0.0, 10.0, 20.0, 30.0, 40.0]))
    z = resample_recording(rec, 0.5, "zoh")
    assert z.t.tolist() == [0.0, 0.5, 1.0, 1.5, 2.0]
    assert z.u.tolist() == [0.0, 1.0, 2.0, 2.0, 4.0] and z.y.tolist() == [0.0, 10.0, 20.0, 20.0, 40.0]
    lin = resample_recording(rec, 0.5, "linear")
    assert lin.u == pytest.approx([0.0, 1.0 + 0.1 / 0.6, 2.0, 2.0 + 0.5 / 0.7, 4.0], rel=1e-15)
    assert lin.y == pytest.approx(10.0 * lin.u, rel=1e-15)
    with pytest.raises(recording.RecordingError, match="not two samples of T = 5 s"):
        resample_recording(rec, 5.0, "zoh")
    with pytest.raises(recording.RecordingError, match="unknown resampling method 'cubic'"):
        resample_recording(rec, 0.5, "cubic")


def test_a_faster_recording_is_refused_unless_resampling_is_asked(cfg, config_file, clean, tmp_path, capsys):
    (t, u, y), (tv, uv, yv) = clean
    est = _csv(tmp_path / "est2k.csv", *_fast(t, u, y))
    val = _csv(tmp_path / "val2k.csv", *_fast(tv, uv, yv))
    assert "resample with --resample zoh|linear" in _fault(tmp_path, config_file, capsys, est, "--data", str(val))
    # Held samples at 2 kHz put back on the 1 ms grid by zero-order hold: identify's model bit for bit.
    ref = identify_from_config(cfg)
    code, out, report = _run(tmp_path, config_file, "--data", str(est), "--data", str(val), "--no-search",
                             "--resample", "zoh")
    assert code == 0, capsys.readouterr().err
    written = parse_config(tomllib.loads(out.read_text()), source="ident.toml")
    assert written.model.A == ref.model.A and written.model.B == ref.model.B_design
    assert "resampled to T: zero-order hold" in (report / "identify_report.md").read_text()
    # Linear interpolation lands on the same samples up to the grid's rounding: the same model closely.
    r = identify_from_recordings(DataIdentOptions(data=(str(est), str(val)), search=False, orders=(3, 3, 1),
                                                  resample="linear"), cfg.T)
    assert np.allclose(r.chosen.model.A, ref.model.A, rtol=1e-6, atol=0)
    assert np.allclose(r.chosen.model.B_design, ref.model.B_design, rtol=1e-5, atol=1e-12)


def test_resampling_does_not_bridge_a_gap(config_file, clean, tmp_path, capsys):
    t, u, y = _fast(*clean[0])
    t = t.copy()
    t[700:] += 0.003  # a 3.5 ms step in a 0.5 ms recording
    p = _csv(tmp_path / "gap.csv", t, u, y)
    assert _fault(tmp_path, config_file, capsys, p, "--resample", "linear") == (
        f"{p}: t: a time-stamp jump of 0.0035 s (> 1.5 its median step) at sample 700")
