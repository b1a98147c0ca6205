"""Every named hard case (tests/hard_cases.py) meets its criterion, with finite images throughout.
`python3 build.py hard-cases` writes the same measurements to docs/hard_cases.md."""
import pytest

from hard_cases import CASES


def test_there_are_at_least_twenty_named_cases():
    assert len(CASES) >= 20 and len({c.name for c in CASES}) == len(CASES)


@pytest.mark.parametrize("case", CASES, ids=[c.name.replace(" ", "_") for c in CASES])
def test_hard_case(case):
    value = case.measure()
    assert case.check(value), f"{case.name}: {case.criterion}; measured {value}"


def test_a_non_finite_image_fails_a_case(monkeypatch):
    """Negative control of the harness: a renderer that leaves a NaN fails every case it touches,
    and the table marks a failing case."""
    import numpy as np
    import hard_cases
    real = hard_cases.render_frame

    def broken(*a, **kw):
        r = real(*a, **kw)
        r.passes["Combined"][0, 0, 0] = np.nan
        return r
    monkeypatch.setattr(hard_cases, "render_frame", broken)
    with pytest.raises(hard_cases.NonFinite):
        hard_cases.zero_strength()
    text, failed = hard_cases.table([c for c in CASES if c.name == "zero light strength"])
    assert failed == ["zero light strength"] and "**FAIL**" in text and "NonFinite" in text
