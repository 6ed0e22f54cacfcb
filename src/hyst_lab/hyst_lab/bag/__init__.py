"""
rosbag2 (Jazzy) bags in MCAP storage, without ROS: written with mcap, read with rosbags.

Modules: errors (BagError), msgdefs (definitions, typestores), writer (BagWriter), reader
(open_bag), repair (a killed recorder's bag). Nothing here imports rclpy.
"""

from __future__ import annotations

from hyst_lab.bag.errors import BagError
from hyst_lab.bag.msgdefs import has_builtin_definition
from hyst_lab.bag.reader import Bag, BagMessage, open_bag
from hyst_lab.bag.writer import BagWriter

__all__ = ['Bag', 'BagError', 'BagMessage', 'BagWriter', 'has_builtin_definition', 'open_bag']
