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
