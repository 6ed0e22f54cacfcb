"""
The one interface of a node's drive, which the plant's and the controller's modes share (ROS-free).

A node is its law, its drive and its I/O: the node declares its parameters, holds the law (the
compiled plant or control law) and its topics, and binds the drive of its mode or time source,
chosen once when it is built. The drive decides when the law steps: the plant's
``hyst_sim.lockstep_drive`` (one step per command) and ``hyst_sim.realtime_drive`` (the loop's
tick), the controller's ``adaptive_ctrl.lockstep_drive`` (one step per new state stamp) and
``adaptive_ctrl.timed_drives`` (the real-time loop, a ROS timer). After building it the node
calls only these two methods; what a drive needs besides (a tick on its loop or timer, a watch of
its peers) is that drive's own method, which the node or the drive hands to a timer or a loop.
"""

from __future__ import annotations

from typing import ParamSpec, Protocol

InputArgs = ParamSpec('InputArgs')


class Drive(Protocol[InputArgs]):
    """
    A node's drive, generic in what it takes as input (``Drive[[JointSample]]``).

    The plant's drives take ``(data, info)``: a command's values and its message info (the
    publisher GID); the controller's take a valid joint-state sample.
    """

    def start(self) -> None:
        """Begin: the node's peers have matched (called once, on the executor thread)."""

    def on_input(self, *args: InputArgs.args, **kwargs: InputArgs.kwargs) -> None:
        """Take one input that the node received (and validated, where the node does)."""
