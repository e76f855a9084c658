"""The section label on the video (issue 12): drawn in the top-left corner, per section,
nothing else changed; without sections the frames are as before."""

from __future__ import annotations

import numpy as np

from dancegraph.examples import example_beats, example_motion
from dancegraph.render.raster import Scene

SIZE = (320, 240)


def test_section_label_is_drawn_per_section_and_nowhere_else():
    m = example_motion()                       # 241 frames at 30 fps
    beats = example_beats().times
    plain = Scene(m, SIZE, beats)
    secs = [{"start": 0.0, "end": 4.0, "label": "A"}, {"start": 4.0, "end": 9.0, "label": "B"}]
    lab = Scene(m, SIZE, beats, sections=secs)
    a, b = 30, 150                             # frames in A and in B
    fa, fb = plain.frame(a).copy(), lab.frame(a).copy()
    diff = np.any(fa != fb, axis=-1)
    ys, xs = np.nonzero(diff)
    assert len(ys) > 50                        # a label was drawn ...
    assert ys.max() < 0.2 * SIZE[1] and xs.max() < 0.5 * SIZE[0]   # ... top left only
    # white text pixels inside it
    assert (fb[diff].min(axis=-1) > 200).sum() > 10
    # another section, another label; the same section, the same label
    corner = (slice(0, int(0.2 * SIZE[1])), slice(0, int(0.5 * SIZE[0])))
    in_b = lab.frame(b)[corner].copy()
    in_b2 = lab.frame(b + 20)[corner].copy()
    plain_b = plain.frame(b)[corner]
    label_b = np.any(in_b != plain_b, axis=-1)
    label_b2 = np.any(in_b2 != plain.frame(b + 20)[corner], axis=-1)
    assert np.array_equal(label_b, label_b2)
    assert not np.array_equal(label_b, diff[corner])
    # outside every section: no label
    tail = Scene(m, SIZE, beats, sections=[(0.0, 2.0, "A")])
    assert np.array_equal(tail.frame(150), plain.frame(150))


def test_without_sections_nothing_is_drawn():
    m = example_motion()[:40]
    beats = example_beats().times
    empty = Scene(m, SIZE, beats, sections=[])
    assert np.array_equal(Scene(m, SIZE, beats).frame(10), empty.frame(10))
