from glob import glob

from setuptools import find_packages, setup

package_name = 'wpmec_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='wpmec developers',
    maintainer_email='dev@wpmec.invalid',
    description='WPMEC bringup: what starts and drives the system: the wpmec command, the node list and launch file, run supervision, experiments, introspection, bag replay and comparison.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'wpmec = wpmec_bringup.cli:main',
        ],
    },
)
