"""rosbag2 Jazzy bags in MCAP storage without ROS: written with mcap, read with rosbags."""

from hyst_lab.bag.errors import BagError
from hyst_lab.bag.msgdefs import has_builtin_definition
from hyst_lab.bag.reader import open_bag, repair_bag
from hyst_lab.bag.writer import BagWriter

__all__ = ['BagError', 'BagWriter', 'has_builtin_definition', 'open_bag', 'repair_bag']
