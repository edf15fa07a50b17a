from glob import glob

from setuptools import find_packages, setup

package_name = 'wpmec_scheduler'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='wpmec developers',
    maintainer_email='dev@wpmec.invalid',
    description='WPMEC schedulers: MURAL device scheduling (alpha*, tau*), Distral multi-task soft Q-learning, baselines, training, and the device-scheduler and policy nodes.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'device_scheduler = wpmec_scheduler.device_scheduler_node:main',
            'policy = wpmec_scheduler.policy_node:main'
        ],
    },
)
