"""A run's verdict from its whole curve (leakyrnn/curve_verdict.py, docs/judging.md#curves): each
verdict on a curve made for it, and the jitter that none of them is."""

import math

import pytest

from leakyrnn.curve_verdict import Curve, blew_up, oscillates, rose, unstable, verdict

EPOCHS = tuple(range(0, 10001, 100))


def curve(errors, **options) -> Curve:
    return Curve(EPOCHS[:len(errors)], tuple(errors), **options)


def learns(to=0.1):
    return [to + (5.0 - to) * math.exp(-k / 10) for k in range(len(EPOCHS))]


@pytest.mark.parametrize("errors, options, expected", [
    (learns(), {}, "stable"),
    ([5.0] + [0.05 if k % 2 else 0.09 for k in range(1, len(EPOCHS))], {}, "stable"),  # jitter near its best
    (learns()[:50] + [6.0] * 51, {}, "blew up"),  # ends above its untrained error
    (learns(), {"non_finite": True}, "blew up"),  # ended on a non-finite value
    (learns()[:50] + [0.5] * 51, {}, "rose after learning"),  # stays above twice its best (0.1 ...)
    (learns()[:95] + [0.2, 2.5, 0.2, 2.5, 0.2, 2.5], {}, "oscillates"),  # swings by half its gain, 12x
    (learns()[:95] + [0.2, 0.5, 0.2, 0.5, 0.2, 0.5], {}, "stable"),  # doubles, but by far less than its gain
])
def test_each_verdict_on_a_curve_made_for_it(errors, options, expected):
    assert verdict(curve(errors, **options)) == expected
    assert unstable(curve(errors, **options)) == (expected != "stable")


def test_the_tail_is_the_last_tenth_of_the_epochs():
    late_rise = learns()[:90] + [0.15] + [0.5] * 10  # epochs 9000 on: 0.15 at 9000, then 0.5
    assert curve(late_rise).tail()[0] == 0.15 and not rose(curve(late_rise))
    assert rose(curve(learns()[:90] + [0.5] * 11))


def test_a_blown_up_run_can_oscillate_too_and_is_reported_as_blown_up():
    errors = learns()[:95] + [1.0, 8.0, 1.0, 8.0, 1.0, 8.0]
    assert blew_up(curve(errors)) and oscillates(curve(errors)) and verdict(curve(errors)) == "blew up"


def test_reading_a_curve_at_an_epoch_and_cutting_it():
    c = curve(learns())
    assert c.at(150) == c.errors[1] and math.isnan(c.at(-1))
    assert c.until(500).epochs == EPOCHS[:6] and c.until(500).untrained == c.untrained
    assert c.reaches(1.0) == next(t for t, e in zip(EPOCHS, c.errors) if e <= 1.0)
    assert c.reaches(0.0) == math.inf
    assert Curve((100, 200), (3.0, 2.0), untrained_error=5.0).untrained == 5.0


def test_a_curve_needs_one_error_per_epoch():
    with pytest.raises(ValueError, match="one error per epoch"):
        Curve((0, 1), (1.0,))
