"""The add-on's side of keeping ReSTIR GI history on disk (the work is in restir_gi_core.history_io).

Problems are reported, never fatal: a frame rendered without history is still a correct frame.
"""
import importlib

import bpy

from ._core import core


def _io():
    return importlib.import_module(core.__name__ + ".history_io")


def load(directory, key, frame, settings, report):
    try:
        return _io().load(bpy.path.abspath(directory), key, frame, settings)
    except (OSError, ValueError, KeyError) as e:
        report({"WARNING"}, f"ReSTIR GI: ignoring an unreadable history cache: {e}")
        return None


def save(directory, key, history, report):
    try:
        _io().save(bpy.path.abspath(directory), key, history)
    except OSError as e:
        report({"WARNING"}, f"ReSTIR GI: could not save the history cache: {e}")
