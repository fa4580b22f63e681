"""The rules of benchmarks/crease_indicators.py: the string it documents as the pipeline's
default check decides as the pipeline's cloud check does."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from nervecore.fitting import flat_or_blend

from .benchmark_module import load_benchmark

DEFAULT_RULE = "h0.016&n0.0067|g3&b2&h0.03&n0.08&c0.8"
reading = st.one_of(st.just(float("nan")), st.floats(0.0, 0.2))


@settings(max_examples=200, deadline=None)
@given(here=reading, near=reading, concentration=st.one_of(st.just(float("nan")), st.floats(0.0, 2.0)),
       length=st.floats(0.0, 10.0), radius=st.one_of(st.just(float("inf")), st.floats(0.0, 5.0)))
def test_the_documented_rule_is_the_pipelines(here, near, concentration, length, radius):
    b = load_benchmark("crease_indicators")
    row = {"v_half": here, "v_one": 0.1, "conf": 0.9, "here": here, "near": near,
           "concentration": concentration, "length": length, "radius": radius}
    pipeline = flat_or_blend(np.array([[here, near, concentration]]), np.array([length]), radii=np.array([radius]))[0]
    assert b._drops(row, b.parse_rule(DEFAULT_RULE)) == bool(pipeline)


def test_bad_rules_fail_before_measuring():
    b = load_benchmark("crease_indicators")
    with pytest.raises(SystemExit, match="bad rule"):
        b.parse_rule("x0.1")
    assert b.parse_rule("g3&c0.8") == [[("length", 3.0), ("concentration", 0.8)]]
