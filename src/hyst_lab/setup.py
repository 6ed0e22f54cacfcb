"""Setuptools script of the ament_python package ``hyst_lab``."""

from setuptools import find_packages, setup

package_name = 'hyst_lab'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        # The Foxglove layout for the recorded bags (repository folder config/foxglove/).
        ('share/' + package_name + '/foxglove', ['../../config/foxglove/hyst_layout.json']),
        # The launch files (ros2 launch hyst_lab paper.launch.py / arm.launch.py /
        # ros2_control.launch.py).
        (
            'share/' + package_name + '/launch',
            ['launch/arm.launch.py', 'launch/paper.launch.py', 'launch/ros2_control.launch.py'],
        ),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Hystadaptive maintainers',
    maintainer_email='maintainers@users.noreply.hystadaptive.example',
    description=(
        'Experiment tools: the hyst CLI, in-process simulation, metrics, plots and a bag '
        'recorder node.'
    ),
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'hyst = hyst_lab.cli:main',
            'recorder = hyst_lab.ros.recorder_node:main',
        ],
    },
)
