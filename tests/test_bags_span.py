"""`Drive.records(start_s=, end_s=)`: one span of a bag, in every storage csc reads.

The span is of receive times, both ends inclusive; it yields exactly the records of a full
pass that fall inside it, in the same order.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from csc.bags import open_drive
from csc.config import Config
from tests.factory import T0, sample_records, write_bag
from tests.mcap_tools import mcap_convert


def _bags(tmp_path: Path) -> dict[str, Path]:
    records = sample_records(2.0)
    bags = {s: write_bag(tmp_path / s / "d", records, s) for s in ("ros1", "mcap", "sqlite3")}
    bags["ros1-mcap"] = mcap_convert(bags["ros1"], tmp_path / "conv" / "d.mcap", chunk_size=4096)
    bags["ros1-mcap unchunked"] = mcap_convert(
        bags["ros1"], tmp_path / "flat" / "d.mcap", chunked=False
    )
    return bags


def _key(record: object) -> tuple[str, float, float]:
    return (type(record).__name__, record.t_s, record.stamp_s)  # type: ignore[attr-defined]


@pytest.mark.parametrize(("lo", "hi"), [(0.5, 1.2), (-1.0, 0.3), (5.0, 6.0)])
def test_a_span_is_the_full_pass_cut_to_it(tmp_path: Path, lo: float, hi: float) -> None:
    for storage, bag in _bags(tmp_path).items():
        with open_drive(bag, Config(), required=()) as drive:
            full = [_key(r) for r in drive.records()]
        with open_drive(bag, Config(), required=()) as drive:
            span = [_key(r) for r in drive.records(start_s=T0 + lo, end_s=T0 + hi)]
        expected = [k for k in full if T0 + lo <= k[1] <= T0 + hi]
        assert span == expected, storage
        if hi < 2.0:
            assert span, storage
