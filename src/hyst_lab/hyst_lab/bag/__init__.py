"""rosbag2 Jazzy bags in MCAP storage without ROS: written with mcap, read with rosbags."""

from hyst_lab.bag.reader import open_bag, repair_bag
from hyst_lab.bag.writer import BagError, BagWriter, has_builtin_definition

__all__ = ['BagError', 'BagWriter', 'has_builtin_definition', 'open_bag', 'repair_bag']
