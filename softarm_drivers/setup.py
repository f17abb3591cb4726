from glob import glob

from setuptools import find_packages, setup

package_name = 'softarm_drivers'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    include_package_data=True,
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='softarm engineers',
    maintainer_email='softarm@softarm.example.org',
    description='softarm hardware drivers: 16 Pololu Jrk linear-actuator controllers and the Pololu Tic rotary and linear stages.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'jrk_driver = softarm_drivers.jrk_driver:main',
            'rotary_stage = softarm_drivers.rotary_stage:main',
            'linear_stage = softarm_drivers.linear_stage:main',
        ],
    },
)
