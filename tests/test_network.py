"""Tests for codegen.network.links: newest-message receivers, losses, replay, distributions and bad input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from codegen.base.config import ConfigError, parse_config
from tools import design_doc
from codegen.network.links import Link, newest_received, realise
from codegen.base.netspec import NetworkError, NetworkSpec, parse_network_table, read_trace


def held_brute_force(delay, lost):
    """At each tick, the largest sender index among frames that arrived by then (-1 if none)."""
    n = len(delay)
    out = []
    for k in range(n):
        arrived = [j for j in range(n) if not lost[j] and j + delay[j] <= k]
        out.append(max(arrived) if arrived else -1)
    return np.array(out)


# --- ordering ----------------------------------------------------------------

def test_an_older_frame_arriving_after_a_newer_one_is_dropped():
    # Frame 0 takes 3 samples, frame 1 only 0: frame 1 is held from tick 1 and
    # frame 0, arriving at tick 3, is older and dropped.
    delay = np.array([3, 0, 5, 5, 5, 5, 5, 5])
    link = Link.of(delay, np.zeros(8, dtype=bool))
    assert link.held.tolist() == [-1, 1, 1, 1, 1, 1, 1, 2]
    assert link.fresh.tolist() == [False, True, False, False, False, False, False, True]
    assert link.age.tolist() == [-1, 0, 1, 2, 3, 4, 5, 5]


def test_of_several_frames_arriving_at_one_tick_the_newest_wins():
    delay = np.array([2, 1, 0, 4])
    held = newest_received(delay, np.zeros(4, dtype=bool))
    assert held.tolist() == [-1, -1, 2, 2]


def test_frames_arriving_after_the_end_are_never_held():
    delay = np.array([10, 10, 10])
    assert newest_received(delay, np.zeros(3, dtype=bool)).tolist() == [-1, -1, -1]


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 6), st.booleans()), min_size=1, max_size=40))
def test_receiver_holds_the_newest_arrived_frame(frames):
    delay = np.array([d for d, _ in frames], dtype=np.int64)
    lost = np.array([x for _, x in frames], dtype=bool)
    link = Link.of(delay, lost)
    assert link.held.tolist() == held_brute_force(delay, lost).tolist()
    assert np.all(np.diff(link.held) >= 0)  # never goes back to an older frame
    assert np.all(link.held <= np.arange(delay.size))
    # A fresh tick is the arrival of the held frame, so the age the controller
    # measures there is exactly that frame's network delay.
    k = np.nonzero(link.fresh)[0]
    assert np.all(link.held[k] + delay[link.held[k]] == k)
    assert np.all(link.age[k] == delay[link.held[k]])
    have = link.held >= 0
    assert np.all(link.age[have] == np.arange(delay.size)[have] - link.held[have])
    assert np.all(link.age[~have] == -1)


# --- loss ----------------------------------------------------------------------

def test_a_lost_frame_is_never_held_and_the_last_value_stays():
    delay = np.zeros(5, dtype=np.int64)
    lost = np.array([False, True, True, False, False])
    link = Link.of(delay, lost)
    assert link.held.tolist() == [0, 0, 0, 3, 4]
    assert link.fresh.tolist() == [True, False, False, True, True]
    assert link.age.tolist() == [0, 1, 2, 0, 0]


def test_everything_lost_means_nothing_held():
    link = Link.of(np.zeros(6, dtype=np.int64), np.ones(6, dtype=bool))
    assert link.held.tolist() == [-1] * 6 and not link.fresh.any()


def test_loss_probability_is_the_share_of_lost_frames():
    spec = NetworkSpec(loss_sc=0.2, loss_ca=0.05)
    net = realise(spec, 20000, seed=3)
    assert net.sc_lost.mean() == pytest.approx(0.2, abs=0.01)
    assert net.ca_lost.mean() == pytest.approx(0.05, abs=0.005)
    assert not realise(NetworkSpec(), 1000, seed=3).sc_lost.any()


# --- replay ---------------------------------------------------------------------

def test_the_same_seed_replays_the_same_realisation():
    spec = NetworkSpec(loss_sc=0.1, loss_ca=0.1)
    a, b = realise(spec, 500, seed=11), realise(spec, 500, seed=11)
    for f in ("sc_delay", "ca_delay", "sc_lost", "ca_lost"):
        assert np.array_equal(getattr(a, f), getattr(b, f))
    c = realise(spec, 500, seed=12)
    assert not np.array_equal(a.sc_delay, c.sc_delay)
    # No seed: the spec's own.
    assert np.array_equal(realise(NetworkSpec(seed=11), 50).sc_delay, realise(NetworkSpec(), 50, seed=11).sc_delay)


# --- distributions -------------------------------------------------------------------

def test_default_splits_d_max_evenly_and_draws_every_value():
    spec = parse_network_table({}, "x.toml", 0, 12)
    assert (spec.sc_delay, spec.ca_delay, spec.distribution) == ((0, 6), (0, 6), "uniform")
    assert spec.max_round_trip == 12
    net = realise(spec, 7000, seed=1)
    for arr in (net.sc_delay, net.ca_delay):
        counts = np.bincount(arr, minlength=7)
        assert counts.size == 7 and np.all(counts > 800)  # uniform: 1000 each expected
    odd = parse_network_table({}, "x.toml", 0, 11)
    assert odd.sc_delay[1] + odd.ca_delay[1] == 11


def test_constant_uses_the_upper_ends():
    spec = parse_network_table({"distribution": "constant", "sc_delay": [1, 2], "ca_delay": [0, 4]}, "x", 0, 12)
    net = realise(spec, 20, seed=5)
    assert set(net.sc_delay.tolist()) == {2} and set(net.ca_delay.tolist()) == {4}


def test_trace_is_read_and_repeated_cyclically(tmp_path):
    (tmp_path / "d.csv").write_text("sc, ca\n# measured on the bench\n1, 2\n3, 0\n0, 5\n")
    assert read_trace(tmp_path / "d.csv") == ((1, 3, 0), (2, 0, 5))
    spec = parse_network_table({"distribution": "trace", "trace": "d.csv"}, "x", 0, 12, tmp_path)
    assert spec.max_round_trip == 5
    net = realise(spec, 7, seed=9)
    assert net.sc_delay.tolist() == [1, 3, 0, 1, 3, 0, 1]
    assert net.ca_delay.tolist() == [2, 0, 5, 2, 0, 5, 2]


@pytest.mark.parametrize("text, why", [
    ("1, -2\n", "delays must be >= 0"),
    ("1, 2\nx, y\n", "line 2"),
    ("sc, ca\n", "no delays"),
])
def test_bad_traces_name_the_problem(tmp_path, text, why):
    (tmp_path / "d.csv").write_text(text)
    with pytest.raises(NetworkError, match=why):
        read_trace(tmp_path / "d.csv")


def test_trace_with_a_round_trip_outside_the_table_is_refused(tmp_path):
    (tmp_path / "d.csv").write_text("7, 6\n")
    with pytest.raises(NetworkError, match=r"network\.trace: round-trip delay up to 13"):
        parse_network_table({"distribution": "trace", "trace": "d.csv"}, "x.toml", 0, 12, tmp_path)


# --- bad input -------------------------------------------------------------------------

@pytest.mark.parametrize("table, field", [
    ({"loss_sc": 1.0}, "network.loss_sc"),
    ({"loss_ca": -0.1}, "network.loss_ca"),
    ({"loss_sc": True}, "network.loss_sc"),
    ({"sc_delay": [0, 7]}, "network.sc_delay"),  # 7 + 6 > d_max = 12
    ({"sc_delay": [3, 1]}, "network.sc_delay"),
    ({"ca_delay": [0]}, "network.ca_delay"),
    ({"distribution": "normal"}, "network.distribution"),
    ({"distribution": "trace"}, "network.trace"),
    ({"seed": -1}, "network.seed"),
    ({"jitter": 1}, "network.jitter"),
])
def test_bad_network_tables_name_the_field(table, field):
    with pytest.raises(NetworkError) as exc:
        parse_network_table(table, "x.toml", 0, 12)
    msg = str(exc.value)
    assert msg.startswith(f"x.toml: {field}: ") and "\n" not in msg


def test_config_reports_network_errors_as_config_errors():
    with pytest.raises(ConfigError, match=r"network\.loss_sc: must be a probability in \[0, 1\)"):
        parse_config(design_doc(network={"loss_sc": 1.5}), "c.toml")
    cfg = parse_config(design_doc(network={"loss_sc": 0.25}), "c.toml")
    assert cfg.network.loss_sc == 0.25
