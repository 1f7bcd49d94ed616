"""bench.darknet reads Darknet's own output (a transcript of Debian's darknet 2018): per
image its network time and its `person:` lines, on every machine (the binary not needed)."""

from __future__ import annotations

import pytest

from bench.darknet import DarknetImage, parse_output

TRANSCRIPT = """\
layer     filters    size              input                output
    0 conv     16  3 x 3 / 1   608 x 608 x   3   ->   608 x 608 x  16  0.319 BFLOPs
Loading weights from yolov3-tiny.weights...Done!
Enter Image Path: /tmp/a/frame000.png: Predicted in 1.061577 seconds.
person: 91%
car: 55%
person: 30%
Enter Image Path: /tmp/a/frame001.png: Predicted in 0.898963 seconds.
Enter Image Path: /tmp/a/frame002.png: Predicted in 0.9 seconds.
person: 26%
Enter Image Path: """


def test_each_image_gets_its_time_and_persons_in_order() -> None:
    assert parse_output(TRANSCRIPT) == [
        DarknetImage("/tmp/a/frame000.png", pytest.approx(1.061577), 2),
        DarknetImage("/tmp/a/frame001.png", pytest.approx(0.898963), 0),
        DarknetImage("/tmp/a/frame002.png", pytest.approx(0.9), 1),
    ]


def test_person_lines_before_any_image_count_for_none() -> None:
    assert parse_output("person: 90%\n") == []
