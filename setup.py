from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'cp_ptp_planner'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        (os.path.join('share', package_name, 'config'), glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    extras_require={
        'test': ['pytest', 'pytest-timeout', 'hypothesis', 'flake8', 'pydocstyle'],
        'bench': ['ruckig', 'toppra', 'roboticstoolbox-python'],
    },
    zip_safe=True,
    maintainer='cp_ptp_planner developers',
    maintainer_email='dev@cp-ptp-planner.invalid',
    description='PTP and CP trajectory server with Pinocchio IK and a simulated arm.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'trajectory_server = cp_ptp_planner.ros.trajectory_server:main',
            'arm_sim = cp_ptp_planner.ros.arm_sim:main',
            'cp-ptp-plan = cp_ptp_planner.cli:main',
            'cp-ptp-demo = cp_ptp_planner.demo:main',
        ],
    },
)
