"""Pairing events with their orders for ``patrol bench latency``, and the quantiles every bench prints."""

import pytest

from patrol.agents.protocol import ENVIRONMENT, EVENT, ORDER
from patrol.bench.latency import EARLY, Answers
from patrol.stats import quantiles


def event(seq, drone, kind, target="-", time=10.0):
    return EVENT.format(seq, drone, kind, target, time, sender=ENVIRONMENT)


def order(seq, drone, kind="EIGHT", target="T1"):
    return ORDER.format(seq, drone, kind, target, 43.5, 1.25, 0.0, 0.0, 0.0, 10.0)


def test_an_event_is_answered_by_the_next_order_for_its_drone():
    a = Answers()
    a.observe(event(1, 1, "SUCCESS", "T0"), 100.000)
    a.observe(event(2, 2, "SUCCESS", "T5"), 100.001)
    a.observe(order(1, 2), 100.004)
    a.observe(order(2, 1), 100.010)
    assert [(round(ms, 6), drone, kind) for ms, drone, kind, *_ in a.answered] == [(3.0, 2, "SUCCESS"),
                                                                                  (10.0, 1, "SUCCESS")]
    assert a.early == 0 and a.unseen == []


def test_a_repeated_event_counts_from_its_first_time():
    a = Answers()
    a.observe(event(7, 1, "FLYING"), 50.0)
    a.observe(event(7, 1, "FLYING"), 55.0)
    a.observe(order(3, 1), 55.002)
    assert a.answered[0][0] == pytest.approx(5002.0)


def test_an_order_heard_before_its_event_counts_as_zero():
    a = Answers()
    a.observe(order(1, 3, "TOFF", "-"), 20.0000)
    a.observe(event(1, 3, "READY"), 20.0 + EARLY / 10)
    assert a.early == 1 and a.answered[0][:3] == (0.0, 3, "READY")
    # ...but not an order long before: that event waits for its own.
    a.observe(order(2, 3), 30.0)
    a.observe(event(2, 3, "FLYING"), 30.0 + 2 * EARLY)
    assert a.early == 1 and len(a.answered) == 1


def test_an_event_left_without_an_order_is_set_apart():
    a = Answers()
    a.observe(event(1, 4, "SUCCESS", "T1"), 10.0)
    a.observe(event(2, 4, "SUCCESS", "T2"), 60.0)
    a.observe(order(9, 4), 60.5)
    a.observe(event(3, 4, "LANDED"), 61.0)  # calls for no order
    assert [u[3] for u in a.unseen] == [1] and a.answered[0][0] == pytest.approx(500.0)


def test_quantiles_are_nearest_rank():
    q = quantiles(range(1, 101))
    assert (q["n"], q["p50"], q["p90"], q["p99"], q["max"], q["mean"]) == (100, 50, 90, 99, 100, 50.5)
    assert quantiles([3.0])["p99"] == 3.0
    assert quantiles([]) == {"n": 0}


def test_histogram_bars_are_proportional_to_counts():
    from patrol.bench.latency import histogram

    ms = [0.5] * 300 + [3.0] * 150 + [7.0] * 2 + [900.0]
    lines = histogram(ms, width=60)
    bars = {line.split()[0]: line.count("#") for line in lines}
    counts = {line.split()[0]: int(line.split()[-2 if "#" in line else -1]) for line in lines}
    assert counts["0-1"] == 300 and counts["2-5"] == 150 and counts[">="] == 1
    assert bars["0-1"] == 60 and bars["2-5"] == 30  # half the count, half the bar
    assert bars["5-10"] == 1 and bars[">="] == 1  # a few samples still show
    assert bars["1-2"] == 0 and sum(counts.values()) == len(ms)
