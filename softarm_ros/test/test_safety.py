"""softarm_ros.safety: the latched stop's state, and the stops a commanding node sees."""
from __future__ import annotations

from softarm_ros.safety import StopLatch, StopsSeen


def test_the_latch_refuses_and_counts_until_enabled():
    latch = StopLatch()
    assert latch.admit() and not latch.enable()
    latch.stop('test')
    assert latch.stopped and not latch.admit() and not latch.admit()
    assert latch.enable() and latch.admit()
    assert latch.counts() == {'stopped': False, 'stops': 1, 'enables': 1, 'refused_while_stopped': 2}


def test_stops_seen_report_edges_and_the_reason():
    seen = StopsSeen()
    assert not seen.any() and seen.reason() is None
    assert seen.update('cylinders', True) and not seen.update('cylinders', True)    # an edge, then none
    assert seen['cylinders'] and not seen['stage'] and seen.any()
    assert seen.reason() == 'cylinders stopped (latched): goals are refused until cylinders/enable'
    assert seen.update('stage', 1)
    assert seen.reason() == ('cylinders and stage stopped (latched): goals are refused until cylinders/enable '
                             'and stage/enable')
    assert seen.update('cylinders', False) and seen.update('stage', False) and seen.reason() is None
