"""
Live view of a run: a Foxglove WebSocket server fed with the run's messages; no ROS.

:class:`LiveView` (view) serves what it is offered as ``(topic, log_time_ns, CDR)``, with the
controller's signals by name (signals) and the run's parameters (parameters);
:func:`feed_bag` (replay) feeds one from a recorded bag, :func:`rate_limits_for` names a bag's
topics in rate limits given as the recorder's.
"""

from hyst_lab.live.errors import LiveViewError
from hyst_lab.live.ports import ensure_port_free
from hyst_lab.live.replay import feed_bag, live_view_for_bag, rate_limits_for
from hyst_lab.live.view import LiveStats, LiveView

__all__ = [
    'LiveStats',
    'LiveView',
    'LiveViewError',
    'ensure_port_free',
    'feed_bag',
    'live_view_for_bag',
    'rate_limits_for',
]
