"""Planned references (companion.references.parse_plan, ReferencePlan): shape, steps, and every malformed plan named."""

from __future__ import annotations

import math

import pytest

from companion.references import ReferencePlan, parse_plan
from protocol.errors import ConfigError

PLAN = "time_s,roll_deg\n0,0\n30,0\n30,30\n# a ramp back\n60,30\n70,0\n"


def test_piecewise_linear_with_a_step() -> None:
    p = parse_plan(PLAN)
    assert isinstance(p, ReferencePlan) and p.end_s == 70.0
    assert p.at(-1.0) == 0.0 and p.at(29.999) == 0.0
    assert p.at(30.0) == pytest.approx(math.radians(30.0))  # right-continuous at the step
    assert p.at(45.0) == pytest.approx(math.radians(30.0))
    assert p.at(65.0) == pytest.approx(math.radians(15.0))  # halfway down the ramp
    assert p.at(100.0) == 0.0


@pytest.mark.parametrize(("text", "line", "words"), [
    ("time,roll\n0,0\n", 1, "header"),
    ("time_s,roll_deg\n0,0\n5,abc\n", 3, "not a number"),
    ("time_s,roll_deg\n0,0\n5\n", 3, "two values"),
    ("time_s,roll_deg\n0,0\n10,5\n5,5\n", 4, "sorted"),
    ("time_s,roll_deg\n0,0\n10,50\n", 3, "bank limit"),
    ("time_s,roll_deg\n-1,0\n", 2, ">= 0"),
    ("time_s,roll_deg\n1,0\n1,5\n1,9\n", 4, "third row"),
    ("time_s,roll_deg\n0,nan\n", 2, "finite"),
])
def test_malformed_plans_name_the_option_and_line(text: str, line: int, words: str) -> None:
    with pytest.raises(ConfigError) as exc:
        parse_plan(text, source="plan.csv")
    msg = str(exc.value)
    assert msg.startswith("--reference-file: plan.csv line ") and f"line {line}:" in msg and words in msg


def test_empty_plans() -> None:
    with pytest.raises(ConfigError, match="empty"):
        parse_plan("\n\n")
    with pytest.raises(ConfigError, match="no rows"):
        parse_plan("time_s,roll_deg\n")
