"""Setup script for lipm_mpc_ros (ament_python; also installable with pip).

colcon and pip both use this file, and put the console scripts in different
places, each where its users look for them:

* ``colcon build`` runs ``setup.py install`` (``setup.py develop`` with
  ``--symlink-install``); setup.cfg's ``[install] install_scripts`` /
  ``[develop] script_dir`` put the scripts into ``<prefix>/lib/lipm_mpc_ros/``,
  where ``ros2 run lipm_mpc_ros <exe>`` looks.
* ``pip install [-e] .`` and ``uv pip install [-e] .`` (the Makefile) build a
  wheel (PEP 517 / PEP 660), and a wheel install does not read those setup.cfg
  sections, so the scripts land in the venv's ``bin/``.

Measured (setuptools 79 under colcon, 84 in pip/uv build isolation): both
colcon modes give ``install/lipm_mpc_ros/lib/lipm_mpc_ros/mpc_node`` and no
``bin/``; pip and uv editable installs give ``.venv/bin/mpc_node``.
test/test_colcon_build.py checks all four. (``tests_require`` is kept for
older colcon/setuptools; setuptools >= 72 only warns that it is unknown.)
"""
from glob import glob

from setuptools import find_packages, setup

package_name = 'lipm_mpc_ros'

# The humanoid body (issue 21, lipm_mpc_ros.body): MuJoCo, the G1 and TALOS models, differential IK
# (optional: `pip install .[humanoid]`; the core and the nodes import none of it).
HUMANOID = ['mujoco>=4.2', 'mink>=1.3', 'example-robot-data>=6.0', 'daqp', 'imageio', 'imageio-ffmpeg']

# Peers timed by the `bench` console script (optional: `pip install .[bench]`).
BENCH_PEERS = [
    'qpmpc',
    'qpsolvers[daqp,proxqp]',
    'cvxpy',
    'daqp',
    'clarabel',
    'osqp',
]

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages',
            ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml') + glob('config/*.rviz')),
        ('share/' + package_name + '/config/plans', glob('config/plans/*.yaml')),
        ('share/' + package_name + '/config/plans/g1', glob('config/plans/g1/*.yaml')),
        ('share/' + package_name + '/config/plans/talos', glob('config/plans/talos/*.yaml')),
        ('share/' + package_name + '/config/robots', glob('config/robots/*.yaml')),
    ],
    install_requires=[
        'setuptools',
        'numpy',
        'numba',  # the feet sampled straight into walking_trajectory (swing_foot._evaluate)
        'threadpoolctl',
        'scipy',
        'pyyaml',
        'proxsuite',
        'matplotlib',
        'mcap',  # ROS 2 bags in MCAP (simulate --bag, the demo's recording): no rosdep key, a pip install
        'daqp',  # the QP ticks' hot-started dual active set (qp_solvers.HotDaqp): no rosdep key, a pip install
    ],
    extras_require={
        # The peers of `bench` (issue 5) are in the test extra too: test/test_bench.py
        # runs them (they install in a few seconds: 1.7 s measured with uv, wheels cached).
        # rosbags and mcap-ros2-support read the bags back (test/test_bag.py), independently of the writer.
        # sphinx and myst-parser build the manual (make docs, test/test_docs.py); pytest-xdist runs make test on every core.
        'test': ['pytest', 'pytest-xdist', 'hypothesis', 'daqp', 'quadprog', 'rosbags', 'mcap-ros2-support',
                 'sphinx', 'myst-parser'] + BENCH_PEERS + HUMANOID,
        'bench': BENCH_PEERS,
        'humanoid': HUMANOID,
    },
    tests_require=['pytest'],
    zip_safe=True,
    python_requires='>=3.10',
    maintainer='lipm_mpc_ros maintainers',
    maintainer_email='maintainers@lipm-mpc.dev',
    description=(
        'Linear-inverted-pendulum MPC walking-pattern generator with rclpy '
        'nodes (MPC, fake robot, footstep-plan publisher).'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'mpc_node = lipm_mpc_ros.ros.mpc_node:main',
            'fake_robot_node = lipm_mpc_ros.ros.fake_robot_node:main',
            'humanoid_sim_node = lipm_mpc_ros.ros.humanoid_sim_node:main',
            'footstep_plan_publisher = lipm_mpc_ros.ros.footstep_plan_publisher:main',
            'simulate = lipm_mpc_ros.cli.simulate:main',
            'bench = lipm_mpc_ros.cli.bench:main',
        ],
    },
)
