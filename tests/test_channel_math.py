"""Channel math (controller.channel_math): expressions over telemetry columns, parsed with `ast`
and walked, never eval'd; hostile input is refused with one line, and nothing it names runs."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from controller.channel_math import MAX_LENGTH, ChannelMathError, evaluate, names, parse

CH = {"ltr": np.array([0.1, -0.2, 0.4]), "a_y": np.array([1.0, 2.0, -3.0]), "v": np.array([1.0, 2.0, 3.0]),
      "theta": np.array([0.0, math.pi / 2, -math.pi / 4])}


@pytest.mark.parametrize("expr, expected", [
    ("ltr * a_y", [0.1, -0.4, -1.2]),
    ("abs(theta) * 57.3", [0.0, 57.3 * math.pi / 2, 57.3 * math.pi / 4]),
    ("v**2 / 9.81", [1 / 9.81, 4 / 9.81, 9 / 9.81]),
    ("-v + 1", [0.0, -1.0, -2.0]),
    ("(v + 1) * (v - 1)", [0.0, 3.0, 8.0]),
    ("deg(theta)", [0.0, 90.0, -45.0]),
    ("max(a_y, 0) + min(v, 2)", [2.0, 4.0, 2.0]),
    ("clip(a_y, -1, 1)", [1.0, 1.0, -1.0]),
    ("sqrt(v) * sin(pi / 2)", [1.0, math.sqrt(2), math.sqrt(3)]),
    ("2", [2.0, 2.0, 2.0]),  # a constant is a flat channel
    ("v / g", [1 / 9.81, 2 / 9.81, 3 / 9.81]),
])
def test_expressions_give_the_arithmetic(expr, expected):
    np.testing.assert_allclose(evaluate(expr, CH), expected, rtol=1e-12, atol=1e-12)


def test_undefined_values_are_nan_not_an_error():
    out = evaluate("sqrt(a_y) + 1 / (v - 2)", CH)
    assert np.isnan(out[1]) and np.isnan(out[2]) and out[0] == pytest.approx(0.0)


def test_names_lists_the_channels_read_not_the_functions_or_constants():
    assert names("abs(ltr) * a_y + pi - sqrt(v)") == {"ltr", "a_y", "v"}


@pytest.mark.parametrize("expr, message", [
    ("ltr * speed", "unknown channel 'speed'"),
    ("foo(v)", "unknown function 'foo'"),
    ("v +* 2", "bad syntax"),
    ("(v + 1", "bad syntax"),
    ("", "expression is empty"),
    ("v + " * 60 + "v", "too long"),
    ("abs(v, 2)", "abs() takes 1 argument, got 2"),
    ("clip(v)", "clip() takes 3 arguments, got 1"),
    ("v > 1", "a comparison is not allowed"),
    ("v % 2", "operator 'Mod' is not allowed"),
    ("~v", "operator 'Invert' is not allowed"),
    ("'abc'", "only numbers and channel names"),
    ("True + v", "only numbers and channel names"),
])
def test_bad_input_is_one_readable_line(expr, message):
    with pytest.raises(ChannelMathError) as err:
        evaluate(expr, CH)
    text = str(err.value)
    assert message in text and "\n" not in text, text


@pytest.mark.parametrize("expr, message", [
    ("__import__('os')", "unknown function '__import__'"),
    ("__import__('os').system('touch /tmp/pwned-channel-math')", "only the functions"),
    ("v.__class__", "attribute access is not allowed"),
    ("().__class__.__bases__[0].__subclasses__()", "only the functions"),
    ("(lambda: 1)()", "only the functions"),
    ("lambda x: x", "lambda is not allowed"),
    ("[x for x in v]", "a comprehension is not allowed"),
    ("sum(x for x in v)", "unknown function 'sum'"),
    ("v[0]", "indexing is not allowed"),
    ("eval('1')", "unknown function 'eval'"),
    ("open('/etc/passwd')", "unknown function 'open'"),
    ("abs(v=1)", "keyword arguments are not allowed"),
    ("(x := 3)", ":= is not allowed"),
    ("v if v else 0", "if/else is not allowed"),
    ("9 ** 9 ** 9", "too large"),
    ("v ** 1e6", "exponent 1e+06 too large"),
    ("2 ** -100", "too large"),
    ("2 ** v ** 30", "too large"),
    ("2 ** (v * 100)", "exponent too large"),
])
def test_hostile_input_is_refused_and_runs_nothing(expr, message, tmp_path):
    with pytest.raises(ChannelMathError) as err:
        evaluate(expr, CH)
    assert message in str(err.value), str(err.value)
    assert not os.path.exists("/tmp/pwned-channel-math")


def test_length_limit_is_on_characters():
    ok = "v" + " + v" * ((MAX_LENGTH - 1) // 4)
    assert len(ok) <= MAX_LENGTH
    with pytest.raises(ChannelMathError, match="too complex|too long"):
        parse(ok + " + v" * 30)


def test_deep_nesting_is_bounded_not_a_recursion_crash():
    with pytest.raises(ChannelMathError, match="too complex"):
        evaluate("-" * 150 + "v", CH)
    # Parentheses alone add no terms: 99 of them around a channel are just the channel.
    np.testing.assert_array_equal(evaluate("(" * 99 + "v" + ")" * 99, CH), CH["v"])


def test_overflow_is_nan_not_inf():
    out = evaluate("exp(v * 1000)", CH)
    assert np.all(np.isnan(out))


def test_unequal_columns_are_refused():
    with pytest.raises(ChannelMathError, match="unequal lengths"):
        evaluate("v + ltr", {"v": np.ones(3), "ltr": np.ones(4)})


@pytest.mark.parametrize("expr, column", [
    ("v +", 4),        # cut short: Python names no column; the error is where the text ends
    ("  v +", 6),      # counted in the text as typed, leading spaces included
    ("v +* 2", 4),
])
def test_a_syntax_error_names_its_real_column(expr, column):
    with pytest.raises(ChannelMathError) as err:
        parse(expr)
    text = str(err.value)
    assert f"bad syntax at column {column}:" in text and "?" not in text, text


def test_a_cut_short_expression_says_so():
    with pytest.raises(ChannelMathError, match="at column 4: the expression ends too early"):
        parse("v +")


def test_an_unknown_channel_lists_the_channels_in_the_callers_order():
    with pytest.raises(ChannelMathError) as err:
        evaluate("speed", {"v": CH["v"], "ltr": CH["ltr"], "a_y": CH["a_y"]})
    assert "(channels: v, ltr, a_y)" in str(err.value)


def test_compare_laps_has_one_list_of_channels():
    """The laps page's hint lists the answer's `math` channels; an unknown channel's error names
    the same channels in the same order (a run's wheel loads only where its plant measures them)."""
    from controller.telemetry import SAMPLE_COLUMNS, WHEEL_COLUMNS
    from server.errors import InvalidInput
    from server.services import lap_compare

    assert lap_compare.MATH_CHANNELS == (*SAMPLE_COLUMNS, *WHEEL_COLUMNS)
    samples = {c: np.zeros(3) for c in (*SAMPLE_COLUMNS, "lap")}
    run = lap_compare._Run(1, {}, samples, [], 1.0, np.zeros(3), {})
    with pytest.raises(InvalidInput) as err:
        lap_compare._values(run, "speed")
    assert str(err.value).split("(channels: ")[1].rstrip(")").split(", ") == list(SAMPLE_COLUMNS)
