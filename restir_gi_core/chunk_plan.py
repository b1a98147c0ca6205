"""How an animation is split into render-farm tasks ("chunks") that keep ReSTIR's temporal reuse.

A task renders the frames ``first .. last`` of a chunk in one process, so within the chunk the
history passes from frame to frame in memory, exactly as in one continuous render.  Its first frame
has no previous frame in that process, so the task starts with ``warmup`` frames before it,
rendered without output (the engine's *Warm-up Frames*, ``history_cache.HistoryCache``): a task
renders ``first - warmup .. last`` and writes ``first .. last``.  A continuous render with the same
*Warm-up Frames* warms up before its first frame too, so the first chunk renders exactly what the
continuous render does, and every frame keeps its own noise pattern (the seed follows the frame).
With a shared history folder a chunk instead starts from the history the chunk before it left
(``history_io``: one file per frame), when that chunk has already finished.

The Flamenco job type and the OpenJD template (``farm_job`` and ``farm_templates`` in the add-on's
devtools) split frames the same way; the tests compare them with ``plan``.
"""
from __future__ import annotations

import re
from dataclasses import dataclass


@dataclass(frozen=True)
class Chunk:
    first: int      # the first frame written
    last: int       # the last frame written
    warmup: int     # frames rendered before `first`, without output

    @property
    def render_from(self) -> int:
        """The first frame the task renders (a warm-up frame when warmup > 0)."""
        return self.first - self.warmup

    @property
    def frames(self) -> range:
        """The frames the task writes."""
        return range(self.first, self.last + 1)

    @property
    def label(self) -> str:
        """Blender's frame-range notation of the written frames ("5..8"; one frame: "5")."""
        return str(self.first) if self.first == self.last else f"{self.first}..{self.last}"


def parse_frames(text: str) -> list:
    """Frame ranges as Blender and Flamenco write them -- "1-8", "1..8", "3, 5-10" -- as sorted,
    merged (first, last) pairs.  Raises ValueError on anything else."""
    ranges = []
    for part in str(text).split(","):
        m = re.fullmatch(r"\s*(-?\d+)\s*(?:(?:-|\.\.)\s*(-?\d+)\s*)?", part)
        if not m:
            raise ValueError(f"frames must look like 1-8 or 3, 5-10 (got {text!r})")
        a = int(m.group(1))
        b = int(m.group(2)) if m.group(2) is not None else a
        if b < a:
            raise ValueError(f"frames: {b} is before {a} in {part.strip()!r}")
        ranges.append((a, b))
    merged = []
    for a, b in sorted(ranges):
        if merged and a <= merged[-1][1] + 1:
            merged[-1] = (merged[-1][0], max(b, merged[-1][1]))
        else:
            merged.append((a, b))
    return merged


def plan(frames, chunk_size: int, warmup: int) -> list:
    """The tasks of an animation: `frames` ("1-8", or (first, last)) in chunks of at most
    `chunk_size` frames, each with `warmup` warm-up frames.  A chunk never spans a gap of the frame
    list (the history of the frame before a gap is not the previous frame's).  Each contiguous range
    of n frames gets ceil(n / chunk_size) chunks of balanced sizes, the longer ones first -- as Open
    Job Description's CONTIGUOUS task chunking splits it (1-10 by 4: 1-4, 5-7, 8-10), so the OpenJD
    template, the Flamenco job type and this plan give the same tasks."""
    if chunk_size < 1:
        raise ValueError(f"the chunk size must be at least 1 (got {chunk_size})")
    if warmup < 0:
        raise ValueError(f"the warm-up must be 0 or more frames (got {warmup})")
    ranges = [tuple(frames)] if isinstance(frames, (tuple, list)) else parse_frames(frames)
    chunks = []
    for a, b in ranges:
        n = b - a + 1
        count = -(-n // chunk_size)
        size, longer = divmod(n, count)
        first = a
        for k in range(count):
            last = first + size + (k < longer) - 1
            chunks.append(Chunk(first, last, warmup))
            first = last + 1
    return chunks
