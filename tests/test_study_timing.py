"""The study's timing repeats (addon/devtools/study/methods.timing_rounds): every row's measured
frame is rendered again once per round over all the rows, each round in its own seeded random
order, and each row's seconds are the median of its renders; Cycles' repeats at a time limit keep
the render of median error (methods.median_run)."""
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
    # Every row once per round.
    assert sorted(log[:3]) == sorted(log[3:]) == ["a", "b", "c"]
    assert medians == [2.0, 1.0, 2.0]        # of (1, 5, 2), (3, 1, 1), (2, 9, 0.5)
    assert all(r.closed for r in rows)
    # No rounds (--quick): the first render's seconds, and the held histories are released.
    more = [FakeRerender("d", [], log)]
    assert timing_rounds([(0.25, more[0])], 0) == [0.25] and more[0].closed


def test_the_rounds_take_different_orders_and_the_same_schedule_every_run():
    from addon.devtools.study.methods import timing_rounds

    def schedule(seed):
        log = []
        rows = [FakeRerender(str(i), [1.0] * 6, log) for i in range(12)]
        timing_rounds([(1.0, r) for r in rows], 6, seed)
        return [log[12 * k:12 * (k + 1)] for k in range(6)]
    rounds = schedule(0)
    assert all(sorted(r, key=int) == [str(i) for i in range(12)] for r in rounds)
    # A fixed order (forwards, or alternating with its reverse) would repeat within six rounds.
    assert len({tuple(r) for r in rounds}) == 6
    assert rounds == schedule(0) and rounds != schedule(1)


def test_cycles_keeps_the_render_of_median_error():
    from addon.devtools.study.methods import median_run
    runs = [("a", 0.30), ("b", 0.10), ("c", 0.20), ("d", 0.50), ("e", 0.40)]
    assert median_run(runs, lambda r: r[1]) == ("a", 0.30)
    assert median_run(runs[1:], lambda r: r[1]) == ("e", 0.40)     # of 0.1, 0.2, 0.4, 0.5: the upper middle
    assert median_run(runs[:1], lambda r: r[1]) == ("a", 0.30)
