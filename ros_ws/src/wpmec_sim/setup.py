from glob import glob

from setuptools import find_packages, setup

package_name = 'wpmec_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='wpmec developers',
    maintainer_email='dev@wpmec.invalid',
    description='WPMEC simulator: the physics core (ROS-free), the batched headless environment, the simulator and recorder nodes, and rosbag2/MCAP tools.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'simulator = wpmec_sim.simulator_node:main',
            'recorder = wpmec_sim.recorder_node:main',
            'fault_injector = wpmec_sim.fault_injector_node:main',
        ],
    },
)
