"""Packaging for crane_ros: an ament_python package and a pip project at once."""

from glob import glob
from pathlib import Path
import xml.etree.ElementTree as ET

from setuptools import find_packages, setup

PACKAGE = 'crane_ros'
# The version lives in package.xml (ament's place for it); crane_ros.__version__ reads the
# installed metadata.
VERSION = ET.parse(Path(__file__).resolve().with_name('package.xml')).getroot().findtext('version')

# The Jazzy wheels; in a sourced ROS workspace these come from the distribution instead.
ROS_WHEELS = [
    'ros-jazzy-rclpy[fastrtps]',
    'ros-jazzy-std-msgs',
    'ros-jazzy-geometry-msgs',
    'ros-jazzy-sensor-msgs',
    'ros-jazzy-rosgraph-msgs',
    'ros-jazzy-diagnostic-msgs',
    'ros-jazzy-visualization-msgs',
    'foxglove-sdk>=0.30',   # crane_live: the live view's WebSocket server
]

NODES = {
    'crane_plant': 'crane_ros.nodes.plant_node:main',
    'crane_controller': 'crane_ros.nodes.controller_node:main',
    'crane_fuzzy_tuner': 'crane_ros.nodes.fuzzy_tuner_node:main',
    'crane_disturbance': 'crane_ros.nodes.disturbance_node:main',
    'crane_recorder': 'crane_ros.nodes.recorder_node:main',
    'crane_scene': 'crane_ros.nodes.scene_node:main',
    'crane_live': 'crane_ros.nodes.live_node:main',
    'crane_graph': 'crane_ros.nodes.container:main',
    'crane-sil': 'crane_ros.cli.main:main',
}

# The built-in control laws, registered like any installed package's
# (crane_ros.control.registry; a plugin package adds its own names to this group).
CONTROLLERS = {
    'bhsmc': 'crane_ros.control.builtin:BhsmcLaw',
    'afbhsmc': 'crane_ros.control.builtin:AfbhsmcLaw',
    'lqr': 'crane_ros.control.builtin:LqrLaw',
}


def _data_files():
    files = [
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', glob('config/*.yaml') + glob('config/*.xml')),
        ('share/' + PACKAGE + '/config/scenarios', glob('config/scenarios/*.yaml')),
        ('share/' + PACKAGE + '/config/batteries', glob('config/batteries/*.yaml')),
        ('share/' + PACKAGE + '/config/foxglove', glob('config/foxglove/*.json')),
    ]
    return [(dest, srcs) for dest, srcs in files if srcs]


setup(
    name=PACKAGE,
    version=VERSION,
    packages=find_packages(exclude=['test', 'test.*']),
    # The YAML files are data_files (share/crane_ros/config), found by crane_ros.runconfig.paths.
    package_data={PACKAGE: ['py.typed']},
    data_files=_data_files(),
    python_requires='>=3.10',
    install_requires=[
        'setuptools',
        'numpy>=1.24',
        'scipy>=1.10',
        'pyyaml>=6',
        'matplotlib>=3.7',
        'mcap>=1.5',   # its public records, RecordBuilder, StreamReader (checked: 1.5, 1.6)
        'mcap-ros2-support>=0.5',
        # the compiled step kernels (crane_ros.plant.jit); without it: the reference path
        'numba>=0.60',
        'zstandard',   # chunk compression (crane_ros.bag.mcap_file), as mcap's own Writer
        'lz4',
    ],
    extras_require={
        'ros': ROS_WHEELS,
        # ruff, mypy and the stubs pinned: a new release must not fail CI on its own.
        'test': ['pytest>=7', 'hypothesis>=6', 'sympy>=1.12', 'rosbags>=0.10', 'pandas>=1.5',
                 'websockets>=12',   # the live view's tests speak the Foxglove protocol
                 'dask[distributed]>=2023.1',
                 'ruff==0.17.7', 'mypy==2.4.1', 'types-PyYAML==6.0.12.20261206'],
        'cluster': ['dask[distributed]>=2023.1'],   # crane-sil sweep --scheduler
    },
    zip_safe=True,
    maintainer='crane_ros developers',
    maintainer_email='crane-ros@example.com',
    description='6-DOF overhead crane SIL: plant, BHSMC/AFBHSMC, recorder, launcher, analysis',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [f'{name} = {target}' for name, target in NODES.items()],
        'crane_ros.controllers': [f'{name} = {target}' for name, target in CONTROLLERS.items()],
    },
)
