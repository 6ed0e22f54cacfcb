"""
The live view's port: its number checked, whether a server listens there, the error naming it.

:func:`ensure_port_free` is the pre-check a tool makes before it starts anything (``hyst run
--live``); :class:`hyst_lab.live.view.LiveView` checks the number, names the port in its error
when the server cannot listen and waits for the port to be free after it stops. No ROS.
"""

from __future__ import annotations

import socket
from typing import Final

from hyst_lab.live.errors import LiveViewError

DEFAULT_HOST: Final = '127.0.0.1'


def ensure_port_free(port: int, host: str = DEFAULT_HOST) -> None:
    """Raise LiveViewError naming ``host:port`` if a server listens there (a pre-check)."""
    check_port_number(port)
    try:
        _bind_probe(host, port)
    except OSError as exc:
        raise LiveViewError(port_message(host, port, exc.strerror or str(exc))) from None


def _bind_probe(host: str, port: int) -> None:
    """Bind a socket to ``host:port`` and close it; raise OSError if one listens there."""
    probe = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        # As a server binds: connections of a past server (TIME_WAIT) do not count, a listener
        # does (Linux refuses the bind then, SO_REUSEADDR or not).
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        probe.bind((host, port))
    finally:
        probe.close()


def port_is_free(host: str, port: int) -> bool:
    """Return True if a server could listen on ``host:port`` now (no one listens there)."""
    try:
        _bind_probe(host, port)
    except OSError:
        return False
    return True


def check_port_number(port: int) -> None:
    """Raise LiveViewError unless ``port`` is an integer 0..65535 (0: the OS picks one)."""
    if not isinstance(port, int) or isinstance(port, bool) or not 0 <= port <= 65535:
        raise LiveViewError(f'live view: port must be an integer 0..65535, got {port!r}')


def port_message(host: str, port: int, why: str) -> str:
    """Return the error text for a port the view cannot listen on, ``why`` its reason."""
    return (
        f'live view: cannot listen on {host}:{port}: {why} (is another live view or '
        f'foxglove_bridge running? choose another port)'
    )
