from glob import glob

from setuptools import find_packages, setup

package_name = 'wpmec_msgs_py'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['fastdds.xml']},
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
    description='WPMEC message contract: topic names, QoS profiles and codecs between the core numpy state and standard common_interfaces messages.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            
        ],
    },
)
