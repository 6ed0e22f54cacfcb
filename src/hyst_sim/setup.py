"""Setuptools script of the ament_python package ``hyst_sim``."""

from setuptools import find_packages, setup

package_name = 'hyst_sim'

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
        'Simulated plants with backlash-like hysteresis (ROS 2 plant node and ROS-free core).'
    ),
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'plant = hyst_sim.plant_node:main',
        ],
    },
)
