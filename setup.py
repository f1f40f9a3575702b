"""ament_python package apds_ros2: the APDS nodes, the ECS simulator and the bridge."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'apds_ros2'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(include=[PACKAGE, f'{PACKAGE}.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        (f'share/{PACKAGE}/config', glob('config/*.yaml')),
        (f'share/{PACKAGE}/launch', glob('launch/*.py')),
    ],
    package_data={PACKAGE: ['data/*.yaml', 'data/scenarios/*.yaml', 'shim/web/*']},
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='APDS maintainers',
    maintainer_email='maintainers@apds.example.org',
    description='Automated package delivery service on ROS 2 Jazzy',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            f'agv_node = {PACKAGE}.agv.node:main',
            f'ss_fcfs_node = {PACKAGE}.scheduler.fcfs_node:main',
            f'ss_edf_node = {PACKAGE}.scheduler.edf_node:main',
            f'ds_node = {PACKAGE}.delivery.node:main',
            f'lifecycle_manager = {PACKAGE}.manager.node:main',
            f'ecs_sim = {PACKAGE}.ecs.node:main',
            f'ros_shim_bridge = {PACKAGE}.bridge.node:main',
            f'apds_bringup = {PACKAGE}.system.bringup:main',
            f'apds_live_view = {PACKAGE}.live.node:main',
            f'apds_recorder = {PACKAGE}.record.node:main',
        ],
    },
)
