from glob import glob

from setuptools import find_packages, setup

package_name = 'softarm_control'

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
    include_package_data=True,
    package_data={package_name: ['data/*.yaml']},
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='softarm engineers',
    maintainer_email='softarm@softarm.example.org',
    description='softarm control: configuration controller (Algorithm 2), positioner (Algorithm 5), recorder, experiments and bringup.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'configuration_controller = softarm_control.configuration_controller:main',
            'positioner = softarm_control.positioner:main',
            'recorder = softarm_control.recorder:main',
            'arm_visualizer = softarm_control.arm_visualizer:main',
            'softarm_experiment = softarm_control.experiments.cli:main',
            'softarm_bringup = softarm_control.bringup:main'
        ],
    },
)
