"""Setuptools script of the ament_python package ``hyst_node_common``."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'hyst_node_common'
# The project's parameter files and Fast DDS profile live in the repository's top-level
# config/ folder; they are installed into share/<package>/config/, where
# hyst_node_common.param_file.default_param_file() finds paper.yaml.
CONFIG_FILES = sorted(glob('../../config/*.yaml')) + ['../../config/fastdds_loopback.xml']
ROS2_CONTROL_FILES = sorted(glob('../../config/ros2_control/*'))

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', CONFIG_FILES),
        # The ros2_control example: controller-manager configuration and robot description.
        (
            'share/' + package_name + '/config/ros2_control',
            sorted(glob('../../config/ros2_control/*')),
        ),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Hystadaptive maintainers',
    maintainer_email='maintainers@users.noreply.hystadaptive.example',
    description=(
        'What every hyst node shares: parameter schemas and files, ROS parameter declaration, '
        'the node runtime, topic names and QoS.'
    ),
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={'console_scripts': []},
)
