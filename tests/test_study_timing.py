"""The study's timing repeats (addon/devtools/study/methods.timing_rounds): every row's measured
frame is rendered again once per round over all the rows, the order reversed every other round,
and each row's seconds are the median of its renders."""
import pytest

pytestmark = pytest.mark.bpy     # the study's modules import bpy


class FakeRerender:
    def __init__(self, name, seconds, log):
        self.name, self.left, self.log, self.closed = name, list(seconds), log, False

    def seconds(self):
        self.log.append(self.name)
        return self.left.pop(0)

    def close(self):
        self.closed = True


def test_the_repeats_run_in_rounds_over_every_row():
    from addon.devtools.study.methods import timing_rounds
    log = []
    rows = [FakeRerender("a", [5.0, 2.0], log), FakeRerender("b", [1.0, 1.0], log),
            FakeRerender("c", [9.0, 0.5], log)]
    medians = timing_rounds([(1.0, rows[0]), (3.0, rows[1]), (2.0, rows[2])], 2)
    # Round 1 in reverse (the first renders ran forwards), round 2 forwards: never one row's
    # renders back to back, except at the turn.
    assert log == ["c", "b", "a", "a", "b", "c"]
    assert medians == [2.0, 1.0, 2.0]        # of (1, 5, 2), (3, 1, 1), (2, 9, 0.5)
    assert all(r.closed for r in rows)
    # No rounds (--quick): the first render's seconds, and the held histories are released.
    more = [FakeRerender("d", [], log)]
    assert timing_rounds([(0.25, more[0])], 0) == [0.25] and more[0].closed
