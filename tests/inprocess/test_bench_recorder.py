"""The recorder benchmark function that ``hyst bench`` calls, at a modest rate."""

from __future__ import annotations

import pytest


@pytest.mark.ros
@pytest.mark.timeout(200)
def test_measure_recorder_lossless_records_everything_sent_at_a_modest_rate(
    ros_domain_id: int,
) -> None:
    from hyst_lab.bench.recorder import _one_rate, measure_recorder_lossless

    sent, _, recorded = _one_rate(2_000, 0.3, ros_domain_id)
    assert sum(sent.values()) == 600 and recorded == sent
    assert measure_recorder_lossless(0.3, rates=(2_000,), domain_id=ros_domain_id) > 0.0
