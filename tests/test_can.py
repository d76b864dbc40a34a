"""Tests of codegen.network.can_bounds: eq. (12), the Davis et al. (2007) RTA, DBC loading and table validation."""

from __future__ import annotations

import heapq
from fractions import Fraction
from pathlib import Path

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from codegen.base.canspec import CanError, CanMessage, CanSpec, frame_bits, transmission_time
from codegen.base.can_table import default_can_spec, load_dbc, parse_can_table
from codegen.network.can_bounds import (
    delay_bounds,
    format_bounds,
    paper_bound,
    paper_bounds,
    response_times,
    to_samples,
)

DATA = Path(__file__).parent / "data"


def us(x):
    # Division, not x * 1e-6: the quotient of exact values is correctly rounded, so
    # us(210) is the double nearest 0.00021, as the analysis's exact results are.
    return x / 1e6


def ms(x):
    return x / 1e3


def msg(name, can_id, dlc, period, **kw):
    return CanMessage(name, can_id, dlc, period, **kw)


# --- frame lengths -----------------------------------------------------------


def test_frame_bits_hand_values():
    # 8 bytes: 34 + 64 + 13 + floor((34 + 64 - 1)/4) = 111 + floor(97/4) = 111 + 24 = 135
    assert frame_bits(8) == 135
    # 0 bytes: 34 + 0 + 13 + floor(33/4) = 47 + 8 = 55
    assert frame_bits(0) == 55
    # 29-bit, 8 bytes: 54 + 64 + 13 + floor(117/4) = 131 + 29 = 160
    assert frame_bits(8, extended=True) == 160


@pytest.mark.parametrize("s", range(9))
def test_frame_bits_closed_form(s):
    assert frame_bits(s) == 55 + 10 * s
    assert frame_bits(s, extended=True) == 80 + 10 * s


@pytest.mark.parametrize("bad", [-1, 9, 2.0, True, "8"])
def test_frame_bits_rejects_bad_dlc(bad):
    with pytest.raises(CanError, match="dlc"):
        frame_bits(bad)


def test_transmission_time():
    # 135 bits at 500 kbit/s = 135 * 2 us = 270 us; 55 bits = 110 us
    assert transmission_time(8, 500e3) == us(270)
    assert transmission_time(0, 500e3) == us(110)
    # 125 kbit/s, 7 bytes: 125 bits * 8 us = 1 ms exactly
    assert transmission_time(7, 125e3) == ms(1)


# --- eq. (12) ---------------------------------------------------------------


def test_paper_bound_j0_j1_j2():
    c = [ms(1), ms(2)]
    # j = 0: no higher priority; (0+2)*136 / 500000 = 272/500000 s = 544 us
    assert paper_bound(0, c) == 272 / 500000
    assert paper_bound(0, []) == us(544)
    # j = 1: 3*136 / (500000 - 136/0.001) = 408 / (500000 - 136000) = 408/364000 s
    #        = 1120.879... us
    assert paper_bound(1, c) == 408 / 364000
    # j = 2: 4*136 / (500000 - 136000 - 136/0.002) = 544 / (364000 - 68000) = 544/296000 s
    #        = 1837.837... us
    assert paper_bound(2, c) == 544 / 296000
    # In samples of T = 1 ms: ceil(0.544) = 1, ceil(1.1209) = 2, ceil(1.8378) = 2
    assert [to_samples(paper_bound(j, c), ms(1)) for j in range(3)] == [1, 2, 2]


def test_paper_bound_other_parameters():
    # l = 100 bits, R = 1 Mbit/s, c_0 = 0.5 ms: j = 1 gives 3*100 / (1e6 - 100/0.0005)
    # = 300 / (1e6 - 2e5) = 300/800000 s = 375 us
    assert paper_bound(1, [ms(0.5)], frame_length=100, bit_rate=1e6) == us(375)


def test_paper_bound_denominator_zero_raises():
    # c_0 = 136/500000 s = 272 us: l/c_0 = 500000 bit/s = R, denominator exactly 0
    assert paper_bound(0, [us(272)]) == us(544)
    with pytest.raises(CanError, match="no delay bound"):
        paper_bound(1, [us(272)])
    with pytest.raises(CanError, match="no delay bound"):
        paper_bound(2, [ms(1), us(300)])  # 136000 + 453333 > 500000


def test_paper_bound_argument_errors():
    with pytest.raises(CanError, match="needs 2 cycle times"):
        paper_bound(2, [ms(1)])
    with pytest.raises(CanError, match="c_0"):
        paper_bound(1, [-ms(1)])
    with pytest.raises(CanError, match="j must be"):
        paper_bound(-1, [])


def test_paper_bounds_use_arbitration_order():
    # Given out of order; j follows the id: Z (0x10) j=0, Y (0x20) j=1, X (0x30) j=2.
    messages = [msg("X", 0x30, 8, ms(5)), msg("Z", 0x10, 1, ms(1)), msg("Y", 0x20, 8, ms(2))]
    assert paper_bounds(messages) == (272 / 500000, 408 / 364000, 544 / 296000)


def test_paper_bounds_names_message_without_bound():
    messages = [msg("FAST", 0x10, 0, us(272)), msg("SLOW", 0x20, 0, 1.0)]
    with pytest.raises(CanError, match="'SLOW'"):
        paper_bounds(messages)


# --- response-time analysis -------------------------------------------------


def test_rta_three_messages_by_hand():
    # 1 Mbit/s, so tau_bit = 1 us and C = 55 + 10 s us:
    #   A: id 0x10, 0 bytes, C = 55 us, T = 200 us, J = 60 us
    #   B: id 0x20, 2 bytes, C = 75 us, T = 300 us
    #   C: id 0x30, 4 bytes, C = 95 us, T = 1000 us
    # U = 55/200 + 75/300 + 95/1000 = 0.275 + 0.25 + 0.095 = 0.62 < 1.
    messages = [
        msg("C", 0x30, 4, us(1000)),
        msg("A", 0x10, 0, us(200), jitter=us(60)),
        msg("B", 0x20, 2, us(300)),
    ]
    a, b, c = response_times(messages, 1e6)
    assert [r.name for r in (a, b, c)] == ["A", "B", "C"]

    # A: B_A = max(75, 95) = 95.
    #   busy: t = 95 + ceil((t + 60)/200)*55, from t = 55:
    #     t=55: ceil(115/200)=1 -> 150; t=150: ceil(210/200)=2 -> 205;
    #     t=205: ceil(265/200)=2 -> 205.  t_A = 205.
    #   Q_A = ceil((205 + 60)/200) = ceil(1.325) = 2.
    #   q=0: w = 95 (no hp) -> R(0) = 60 + 95 - 0 + 55 = 210
    #   q=1: w = 95 + 55 = 150 -> R(1) = 60 + 150 - 200 + 55 = 65
    #   R_A = 210 > D_A = T_A = 200: not schedulable.
    assert (a.transmission, a.blocking, a.busy_period) == (us(55), us(95), us(205))
    assert a.instances == (us(210), us(65))
    assert a.response == us(210) and a.worst_instance == 0
    assert not a.schedulable

    # B: B_B = 95.
    #   busy: t = 95 + ceil((t+60)/200)*55 + ceil(t/300)*75, from t = 75:
    #     t=75: 1,1 -> 225; t=225: ceil(285/200)=2, 1 -> 280; t=280: ceil(340/200)=2, 1 -> 280.
    #   Q_B = ceil(280/300) = 1.
    #   q=0: w = 95 + ceil((w + 60 + 1)/200)*55 from w = 95:
    #     w=95: ceil(156/200)=1 -> 150; w=150: ceil(211/200)=2 -> 205;
    #     w=205: ceil(266/200)=2 -> 205.
    #   R_B = 0 + 205 + 75 = 280 <= 300: schedulable.
    assert (b.transmission, b.blocking, b.busy_period) == (us(75), us(95), us(280))
    assert b.instances == (us(280),)
    assert b.schedulable

    # C: lowest priority, B_C = 0.
    #   busy: t = ceil((t+60)/200)*55 + ceil(t/300)*75 + ceil(t/1000)*95, from t = 95:
    #     t=95: 1,1,1 -> 225; t=225: 2,1,1 -> 280; t=280: ceil(340/200)=2,1,1 -> 280.
    #   Q_C = ceil(280/1000) = 1.
    #   q=0: w = ceil((w+61)/200)*55 + ceil((w+1)/300)*75 from w = 0:
    #     w=0: 1,1 -> 130; w=130: ceil(191/200)=1, ceil(131/300)=1 -> 130.
    #   R_C = 130 + 95 = 225.
    assert (c.transmission, c.blocking, c.busy_period) == (us(95), 0.0, us(280))
    assert c.instances == (us(225),)
    assert c.schedulable and c.deadline == us(1000)


def davis_set(deadline_c=None):
    # The example shape of Davis et al. (2007), Sect. 4: three messages at
    # 125 kbit/s (tau_bit = 8 us) with 7 data bytes, so C = 125 bits = 1 ms each.
    return [
        msg("A", 1, 7, ms(2.5)),
        msg("B", 2, 7, ms(3.5)),
        msg("C", 3, 7, ms(3.5), deadline=deadline_c),
    ]


def test_rta_worst_case_is_not_the_first_instance():
    # All times in ms; tau = 0.008.  U = 1/2.5 + 1/3.5 + 1/3.5 = 0.9714 < 1.
    # Message C (lowest, B_C = 0):
    #   busy: t = ceil(t/2.5) + ceil(t/3.5) + ceil(t/3.5), from t = 1:
    #     t=1 -> 1+1+1 = 3; t=3 -> 2+1+1 = 4; t=4 -> 2+2+2 = 6; t=6 -> 3+2+2 = 7;
    #     t=7 -> ceil(2.8)=3 + 2 + 2 = 7.  t_C = 7.
    #   Q_C = ceil(7/3.5) = 2 instances.
    #   q=0: w = ceil((w+0.008)/2.5) + ceil((w+0.008)/3.5) from w = 0:
    #     w=0 -> 1+1 = 2; w=2 -> ceil(0.8032)=1 + ceil(0.5737)=1 = 2.
    #     R(0) = 0 + 2 - 0 + 1 = 3.0  (what Tindell's original analysis reports)
    #   q=1: w = 1 + ceil((w+0.008)/2.5) + ceil((w+0.008)/3.5) from w = max(2, 1) = 2:
    #     w=2 -> 1+1+1 = 3; w=3 -> 1+2+1 = 4; w=4 -> 1+2+2 = 5;
    #     w=5 -> 1 + ceil(2.0032)=3 + ceil(1.4309)=2 = 6;
    #     w=6 -> 1 + ceil(2.4032)=3 + ceil(1.7166)=2 = 6.
    #     R(1) = 0 + 6 - 3.5 + 1 = 3.5
    #   R_C = 3.5 from the second instance.
    a, b, c = response_times(davis_set(), 125e3)
    assert c.busy_period == ms(7)
    assert c.instances == (ms(3), ms(3.5))
    assert c.response == ms(3.5) and c.worst_instance == 1
    assert c.schedulable  # R = D = 3.5 ms exactly: met, with nothing to spare

    # Message B (B_B = 1):
    #   busy: t = 1 + ceil(t/2.5) + ceil(t/3.5) from 1: 3 -> 1+2+1 = 4 -> 1+2+2 = 5 -> 5.
    #   Q_B = ceil(5/3.5) = 2.
    #   q=0: w = 1 + ceil((w+0.008)/2.5) from 1: 2 -> 2.  R(0) = 2 + 1 = 3.
    #   q=1: w = 1 + 1 + ceil((w+0.008)/2.5) from 2: 3 -> 4 -> 1+1+ceil(1.6032)=2 = 4.
    #        R(1) = 4 - 3.5 + 1 = 1.5.
    assert b.instances == (ms(3), ms(1.5))
    # Message A (B_A = 1): t = 1 + ceil(t/2.5) from 1 -> 2 -> 2; Q = 1; w = 1, R = 2.
    assert a.instances == (ms(2),)


def test_rta_catches_deadline_miss_the_first_instance_hides():
    # D_C = 3.4 ms: the q = 0 instance (3.0 ms) would pass, the q = 1 one (3.5 ms) misses.
    c = response_times(davis_set(deadline_c=ms(3.4)), 125e3)[2]
    assert c.instances[0] <= ms(3.4) < c.response
    assert not c.schedulable


def test_rta_horizon_stops_iteration():
    # B's busy period (5 ms, computed below) is more than one 3.5 ms period, so a
    # 1-period horizon stops it before C is reached.
    with pytest.raises(CanError, match="'B': busy period exceeds the horizon of 1 x"):
        response_times(davis_set(), 125e3, horizon_periods=1)
    with pytest.raises(CanError, match="horizon_periods"):
        response_times(davis_set(), 125e3, horizon_periods=0)


def test_rta_utilisation_one_raises():
    # One 8-byte frame (270 us at 500 kbit/s) every 270 us: U = 1 exactly.
    with pytest.raises(CanError, match="utilisation 1.0000 >= 1"):
        response_times([msg("FULL", 0x10, 8, us(270))], 500e3)
    # Two messages: 270/500 + 270/540 = 0.54 + 0.5 = 1.04
    with pytest.raises(CanError, match=">= 1"):
        response_times([msg("P", 1, 8, us(500)), msg("Q", 2, 8, us(540))], 500e3)
    # Just below one: 270/271 is fine, the single frame waits for nothing.
    (r,) = response_times([msg("ALMOST", 0x10, 8, us(271))], 500e3)
    assert r.response == us(270)


def test_rta_mixed_standard_and_extended_order():
    # Extended 0x04000000 has base id 0x100 (>> 18), so it loses to standard 0x0FF and to
    # standard 0x100 (dominant RTR beats recessive SRR) but beats standard 0x101.
    messages = [
        msg("S101", 0x101, 0, ms(10)),
        msg("X100", 0x100 << 18, 0, ms(10), extended=True),
        msg("S100", 0x100, 0, ms(10)),
        msg("S0FF", 0x0FF, 0, ms(10)),
    ]
    assert [r.name for r in response_times(messages)] == ["S0FF", "S100", "X100", "S101"]


def simulate_bus(frames, offsets, horizon):
    """Response times (integer time units) of every instance on a non-preemptive bus.

    ``frames`` are (C, T) in priority order, instances released at
    ``offset + n T < horizon``.  Whenever the bus is idle the highest-priority
    pending frame starts; a frame released at that very instant takes part.
    Instances of one message leave in release order.
    """
    releases = [(o, k) for k, o in enumerate(offsets)]
    heapq.heapify(releases)
    pending: list[tuple[int, int]] = []  # (priority, release time)
    responses: list[list[int]] = [[] for _ in frames]
    now = 0
    while True:
        while releases and releases[0][0] <= now:
            t, k = heapq.heappop(releases)
            heapq.heappush(pending, (k, t))
            if t + frames[k][1] < horizon:
                heapq.heappush(releases, (t + frames[k][1], k))
        if not pending:
            if not releases:
                return responses
            now = releases[0][0]
            continue
        k, t = heapq.heappop(pending)
        now += frames[k][0]
        responses[k].append(now - t)


def test_simulated_davis_set_shows_second_instance():
    # The Davis set in units of 0.5 ms: C = 2 for all, T = 5, 7, 7; all released at 0.
    #   0-2 A, 2-4 B, 4-6 C (C's 1st instance: 6 units = 3.0 ms)
    #   A@5: 6-8 A; B@7, C@7 wait; 8-10 B; A@10: 10-12 A; 12-14 C (2nd: 14 - 7 = 7 = 3.5 ms)
    # The synchronous release reaches the RTA's R_C(0) and R_C(1) exactly.
    seen = simulate_bus([(2, 5), (2, 7), (2, 7)], [0, 0, 0], horizon=14)
    assert seen[2] == [6, 7]
    rta = response_times(davis_set(), 125e3)[2]
    assert tuple(ms(0.5 * x) for x in seen[2]) == rta.instances


@settings(max_examples=40, deadline=None)
@given(
    st.lists(
        st.tuples(st.integers(0, 8), st.sampled_from([400, 500, 600, 800, 1000, 1200, 2000])),
        min_size=1,
        max_size=5,
    ),
    st.data(),
)
def test_rta_bounds_simulated_bus(spec, data):
    # Soundness: no simulated response exceeds the RTA bound, for random release
    # offsets.  At 1 Mbit/s a bit is 1 us, so the simulation runs in integer us.
    frames = [(55 + 10 * dlc, period) for dlc, period in spec]
    assume(sum(Fraction(c, t) for c, t in frames) < Fraction(95, 100))
    messages = [msg(f"M{k}", k, dlc, us(period)) for k, (dlc, period) in enumerate(spec)]
    offsets = [data.draw(st.integers(0, t - 1)) for _, t in frames]
    seen = simulate_bus(frames, offsets, horizon=12000)
    for observed, r in zip(seen, response_times(messages, 1e6)):
        assert us(max(observed)) <= r.response


# --- conversion to samples and d_M ------------------------------------------


def test_to_samples_exact_at_multiples():
    assert 0.0175 / 0.0025 > 7  # 7.000000000000001 in floats ...
    assert to_samples(0.0175, 0.0025) == 7  # ... but 17.5 ms is exactly 7 periods of 2.5 ms
    assert to_samples(0.0030001, 0.001) == 4
    assert to_samples(0.0, 0.001) == 0
    with pytest.raises(CanError, match="T"):
        to_samples(0.001, 0.0)


def loop_table(**extra):
    # A 4-message bus at 500 kbit/s, T = 1 ms:
    #   HI  0x050, 8 bytes, 10 ms (C = 270 us)
    #   SEN 0x100, 2 bytes, 1 ms  (C = 75*2 = 150 us), sensor
    #   ACT 0x110, 2 bytes, 1 ms  (C = 150 us), actuator
    #   LO  0x400, 8 bytes, 100 ms (C = 270 us)
    table = {
        "messages": [
            {"name": "HI", "id": 0x050, "dlc": 8, "period": 0.010},
            {"name": "SEN", "id": 0x100, "dlc": 2, "period": 0.001, "role": "sensor"},
            {"name": "ACT", "id": 0x110, "dlc": 2, "period": 0.001, "role": "actuator"},
            {"name": "LO", "id": 0x400, "dlc": 8, "period": 0.100},
        ]
    }
    table.update(extra)
    return table


def test_delay_bounds_d_max_by_hand():
    # eq. (12), l = 136, R = 500000:
    #   SEN j=1: 3*136 / (500000 - 136/0.01) = 408 / 486400 = 838.8 us -> 1 sample
    #   ACT j=2: 4*136 / (486400 - 136/0.001) = 544 / 350400 = 1552.5 us -> 2 samples
    #   d_M(eq.12) = 1 + 2 = 3
    # RTA (tau = 2 us):
    #   SEN: B = 270 (LO), hp = HI. w = 270 + ceil((w+2)/10000)*270 from 270 -> 540 -> 540.
    #        busy: t = 270 + ceil(t/10000)*270 + ceil(t/1000)*150 from 150 -> 690 -> 690, Q = 1.
    #        R = 540 + 150 = 690 us -> 1 sample
    #   ACT: B = 270, hp = HI, SEN. w = 270 + 270*ceil((w+2)/10000) + 150*ceil((w+2)/1000)
    #        from 270: 690 -> 690.  busy: 270 + 270 + 150 + 150 = 840, Q = 1.
    #        R = 690 + 150 = 840 us -> 1 sample
    #   d_M(RTA) = 1 + 1 = 2, the one the design uses.
    spec = parse_can_table(loop_table(), "t.toml")
    r = delay_bounds(spec, 1e-3)
    sen, act = r.message("SEN"), r.message("ACT")
    assert (sen.priority, act.priority) == (1, 2)
    assert sen.paper_s == 408 / 486400 and act.paper_s == 544 / 350400
    assert (sen.paper_samples, act.paper_samples, r.d_max_paper) == (1, 2, 3)
    assert (sen.rta_s, act.rta_s) == (us(690), us(840))
    assert (sen.rta_samples, act.rta_samples, r.d_max_rta) == (1, 1, 2)
    assert r.d_max == r.d_max_rta and r.method == "rta"
    assert (sen.role, act.role, r.message("HI").role) == ("sensor", "actuator", None)
    assert r.all_schedulable
    with pytest.raises(KeyError):
        r.message("NOPE")
    with pytest.raises(CanError, match="T"):
        delay_bounds(spec, -1e-3)


def test_format_bounds_table():
    text = format_bounds(delay_bounds(parse_can_table(loop_table(), "t.toml"), 1e-3))
    assert text.endswith("\n")
    assert "d_M (eq. 12) = 1 + 2 = 3 samples" in text
    assert "d_M (RTA)    = 1 + 1 = 2 samples" in text
    assert "design uses d_M = 2 (RTA)" in text
    row = next(line for line in text.splitlines() if line.split()[1:2] == ["ACT"])
    assert row.split() == [
        "2", "ACT", "0x110", "2", "1", "actuator",
        "1552.5", "2", "150.0", "270.0", "840.0", "0", "1", "1", "yes",
    ]
    assert "warning" not in text


def test_default_set_reports_both_bounds():
    # The default set's numbers, recorded (not tuned): eq. (12) gives
    # 2 + 3 = 5 samples and the RTA 1 + 2 = 3; the paper's 12 does not come out.
    # CLUTCH_SENSOR's RTA bound is exactly 1.000 ms = T:
    #   B = 270, hp = EMS (270, 5 ms), ESP (270, 10 ms): w = 270 + 270 + 270 = 810,
    #   R = 810 + 190 = 1000 us -> ceil(1.000) = 1 sample (exact arithmetic matters here).
    # CLUTCH_VALVE_CMD: w = 270 + 270 + 270 + 2*190 = 1190 (the sensor's second frame
    #   is queued at 1000 us < w + tau), R = 1190 + 190 = 1380 us > D = 1 ms.
    r = delay_bounds(default_can_spec(), 1e-3)
    assert len(r.messages) == 10
    assert r.message("CLUTCH_SENSOR").rta_s == us(1000)
    assert r.message("CLUTCH_VALVE_CMD").rta_s == us(1380)
    assert (r.d_max_paper, r.d_max_rta, r.d_max) == (5, 3, 3)
    assert not r.message("CLUTCH_VALVE_CMD").schedulable
    assert "warning: deadline missed by CLUTCH_VALVE_CMD" in format_bounds(r)
    assert 0.52 < r.utilisation < 0.53


# --- DBC files --------------------------------------------------------------


def test_load_dbc_small_file():
    ms = load_dbc(DATA / "can_small.dbc")
    assert [(m.name, m.can_id, m.dlc, m.period) for m in ms] == [
        ("EMS_1", 0x080, 8, 0.010),
        ("CLUTCH_SENSOR", 0x100, 4, 0.001),
        ("CLUTCH_CMD", 0x110, 4, 0.001),
        ("TCU_STATUS", 0x400, 2, 0.100),
    ]
    assert all(m.jitter == 0.0 and m.deadline == m.period for m in ms)


def test_load_dbc_malformed_names_file():
    with pytest.raises(CanError, match=r"can_malformed\.dbc: not a valid DBC file") as exc:
        load_dbc(DATA / "can_malformed.dbc")
    assert "\n" not in str(exc.value)


def test_load_dbc_missing_cycle_time_names_message():
    with pytest.raises(CanError, match=r"can_no_cycle\.dbc: message 'TCU_STATUS': no cycle time"):
        load_dbc(DATA / "can_no_cycle.dbc")


def test_load_dbc_missing_file():
    with pytest.raises(CanError, match=r"nowhere\.dbc: cannot read"):
        load_dbc(DATA / "nowhere.dbc")


def test_parse_table_from_dbc_relative_to_base_dir():
    spec = parse_can_table(
        {"dbc": "can_small.dbc", "sensor": "CLUTCH_SENSOR", "actuator": "CLUTCH_CMD"},
        "cfg.toml",
        base_dir=DATA,
    )
    assert spec.dbc == DATA / "can_small.dbc"
    assert [m.name for m in spec.messages][:2] == ["EMS_1", "CLUTCH_SENSOR"]
    r = delay_bounds(spec, 1e-3)
    assert f"from {DATA / 'can_small.dbc'}" in format_bounds(r)


def test_parse_table_dbc_plus_extra_messages():
    spec = parse_can_table(
        {
            "dbc": "can_small.dbc",
            "messages": [{"name": "EXTRA", "id": 0x090, "dlc": 1, "period": 0.02}],
            "sensor": "CLUTCH_SENSOR",
            "actuator": "CLUTCH_CMD",
        },
        "cfg.toml",
        base_dir=DATA,
    )
    assert [m.name for m in spec.messages][:2] == ["EMS_1", "EXTRA"]


@pytest.mark.parametrize(
    "dbc, reason",
    [
        ("can_malformed.dbc", r"can\.dbc: .*can_malformed\.dbc: not a valid DBC file"),
        ("can_no_cycle.dbc", r"can\.dbc: .*message 'TCU_STATUS': no cycle time"),
        ("missing.dbc", r"can\.dbc: .*missing\.dbc: cannot read"),
    ],
)
def test_parse_table_dbc_errors(dbc, reason):
    table = {"dbc": dbc, "sensor": "CLUTCH_SENSOR", "actuator": "CLUTCH_CMD"}
    with pytest.raises(CanError, match=r"^cfg\.toml: " + reason):
        parse_can_table(table, "cfg.toml", base_dir=DATA)


# --- table validation -------------------------------------------------------


def with_message(i, **changes):
    table = loop_table()
    entry = dict(table["messages"][i])
    for key, value in changes.items():
        if value is None:
            entry.pop(key, None)
        else:
            entry[key] = value
    table["messages"][i] = entry
    return table


@pytest.mark.parametrize(
    "table, expected",
    [
        (loop_table(baud=500e3), "can.baud: unknown key"),
        (loop_table(bit_rate="500k"), "can.bit_rate: must be a positive number"),
        (loop_table(bit_rate=-1.0), "can.bit_rate: must be a positive number"),
        (loop_table(frame_bits_paper=136.0), "can.frame_bits_paper: must be a positive integer"),
        (loop_table(dbc=5), "can.dbc: must be a file path string"),
        (loop_table(messages={"name": "X"}), "can.messages: must be a list of tables"),
        ({"messages": []}, "can.messages: no messages"),
        (loop_table(messages=[5]), "can.messages[0]: must be a table"),
        (with_message(0, cycle=0.01), "can.messages[0].cycle: unknown key"),
        (with_message(1, period=None), "can.messages[1].period: missing"),
        (with_message(1, period="1ms"), "can.messages[1].period: must be a positive number"),
        (with_message(1, period=-0.001), "can.messages[1].period: must be a positive number"),
        (with_message(1, jitter=-1e-4), "can.messages[1].jitter: must be a non-negative number"),
        (with_message(1, deadline=0.0), "can.messages[1].deadline: must be a positive number"),
        (with_message(1, dlc=9), "can.messages[1].dlc: must be 0..8"),
        (with_message(1, dlc=2.0), "can.messages[1].dlc: must be an integer"),
        (with_message(1, id="0x100"), "can.messages[1].id: must be an integer"),
        (with_message(1, id=0x800), "can.messages[1].id: must be an 11-bit standard"),
        (with_message(1, extended="yes"), "can.messages[1].extended: must be true or false"),
        (with_message(1, name=""), "can.messages[1].name: must be a non-empty string"),
        (with_message(1, role="controller"), "can.messages[1].role: must be \"sensor\" or"),
        (with_message(2, id=0x100), "can.messages[2].id: 0x100 is already used by 'SEN'"),
        (
            with_message(2, name="SEN"),
            "can.messages[2].name: 'SEN' is already defined by can.messages[1]",
        ),
        (with_message(2, role="sensor"), "can.messages: role 'sensor' given to 'SEN' and 'ACT'"),
        (with_message(2, role=None), "can.actuator: missing"),
        (loop_table(sensor="NOPE"), "can.sensor: 'NOPE' disagrees with role"),
        (loop_table(sensor=3), "can.sensor: must be a message name"),
        (
            {"messages": loop_table()["messages"][:1], "sensor": "HI", "actuator": "GHOST"},
            "can.actuator: 'GHOST' is not a message of the set",
        ),
        (
            {"messages": loop_table()["messages"][:1], "sensor": "HI", "actuator": "HI"},
            "can.actuator: 'HI' is also the sensor message",
        ),
        # 270 us of HI every 270 us: RTA utilisation 1 + the rest
        (with_message(0, period=270e-6), "can.messages: bus utilisation"),
    ],
)
def test_parse_table_errors(table, expected):
    with pytest.raises(CanError) as exc:
        parse_can_table(table, "cfg.toml")
    text = str(exc.value)
    assert text.startswith("cfg.toml: "), text
    assert expected in text, text
    assert "\n" not in text
    assert isinstance(exc.value, ValueError)


def test_eq12_without_bound_is_reported_not_rejected():
    # SEN every 272 us: for ACT (j = 2) eq. (12) has 500000 - 136/0.01 - 136/0.000272
    # = -13600 < 0 in the denominator, while the RTA load 270/10000 + 150/272 + 150/1000
    # + 270/100000 = 0.73 stays below 1.  The set is valid; eq. (12) just has no figure.
    spec = parse_can_table(with_message(1, period=272e-6), "cfg.toml")
    r = delay_bounds(spec, 1e-3)
    assert r.message("SEN").paper_samples == 1
    assert r.message("ACT").paper_s is None and r.message("ACT").paper_samples is None
    assert r.d_max_paper is None and r.d_max == r.d_max_rta
    text = format_bounds(r)
    assert "d_M (eq. 12): no bound" in text
    row = next(line for line in text.splitlines() if line.split()[1:2] == ["ACT"])
    assert row.split()[6:8] == ["none", "-"]


def test_parse_table_roles_by_name_and_defaults():
    table = loop_table()
    for entry in table["messages"]:
        entry.pop("role", None)
    table.update(sensor="SEN", actuator="ACT", bit_rate=250_000, frame_bits_paper=130)
    spec = parse_can_table(table, "cfg.toml")
    assert (spec.sensor, spec.actuator) == ("SEN", "ACT")
    assert (spec.bit_rate, spec.frame_bits_paper) == (250e3, 130)
    assert spec.messages[1].deadline == 0.001 and spec.messages[1].jitter == 0.0
    # Both ways at once are fine when they agree.
    assert parse_can_table(loop_table(sensor="SEN"), "cfg.toml").sensor == "SEN"


def test_parse_table_not_a_table():
    with pytest.raises(CanError, match="^cfg.toml: can: must be a table"):
        parse_can_table([1, 2], "cfg.toml")


def test_canmessage_and_canspec_validate_directly():
    with pytest.raises(CanError, match="message 'X': period"):
        CanMessage("X", 0x10, 8, 0.0)
    good = [msg("S", 1, 1, ms(1)), msg("A", 2, 1, ms(1))]
    with pytest.raises(CanError, match="can.sensor: 'Q'"):
        CanSpec(tuple(good), sensor="Q", actuator="A")
    with pytest.raises(CanError, match="can.messages: the message set is empty"):
        CanSpec((), sensor="S", actuator="A")
    spec = CanSpec(tuple(reversed(good)), sensor="S", actuator="A")
    assert [m.name for m in spec.messages] == ["S", "A"]
