"""restir_gi_core.memory: frames allocate without numpy's huge-page advice, and numpy's own setting
comes back afterwards (the add-on shares numpy with Blender and other add-ons)."""
import threading

import pytest

from restir_gi_core import memory, renderer
from restir_gi_core.memory import huge_page_advice, regular_pages
from restir_gi_core import RenderSettings
from scenes import cornell_box

pytestmark = pytest.mark.skipif(huge_page_advice() is None, reason="this numpy has no huge-page switch")


def test_the_advice_is_off_inside_and_restored_after():
    for before in (True, False):
        memory._set_madvise_hugepage(before)
        with regular_pages():
            assert huge_page_advice() is False
            with regular_pages():
                assert huge_page_advice() is False
            assert huge_page_advice() is False      # the inner block does not restore early
        assert huge_page_advice() is before
    memory._set_madvise_hugepage(True)


def test_overlapping_blocks_in_two_threads_restore_once_both_end():
    memory._set_madvise_hugepage(True)
    inside, release = threading.Event(), threading.Event()

    def other():
        with regular_pages():
            inside.set()
            release.wait(5)
    t = threading.Thread(target=other)
    with regular_pages():
        t.start()
        inside.wait(5)
    assert huge_page_advice() is False              # the other thread's block is still open
    release.set()
    t.join()
    assert huge_page_advice() is True


def test_a_frame_renders_without_the_advice(monkeypatch):
    seen = []
    frame = renderer._render_frame

    def spy(*args):
        seen.append(huge_page_advice())
        return frame(*args)
    monkeypatch.setattr(renderer, "_render_frame", spy)
    memory._set_madvise_hugepage(True)
    renderer.render_frame(cornell_box(), RenderSettings(8, 8, samples=1, integrator="pt"))
    assert seen == [False]
    assert huge_page_advice() is True
