from glob import glob

from setuptools import find_packages, setup

package_name = 'softarm_perception'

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
    description='softarm perception nodes: the OptiTrack NatNet endpoint publisher and the singleSegInvKin state estimator.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'mocap_endpoints = softarm_perception.mocap_endpoints:main',
            'state_estimator = softarm_perception.state_estimator:main'
        ],
    },
)
