"""Setuptools script of the ament_python package ``adaptive_ctrl``."""

from setuptools import find_packages, setup

package_name = 'adaptive_ctrl'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Hystadaptive maintainers',
    maintainer_email='maintainers@users.noreply.hystadaptive.example',
    description=(
        'Neural-network adaptive command-filter controller for nonlinear systems with '
        'backlash-like hysteresis (ROS 2 controller node and ROS-free core).'
    ),
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'controller = adaptive_ctrl.controller_node:main',
        ],
    },
)
