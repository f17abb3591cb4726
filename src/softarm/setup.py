from setuptools import find_packages, setup

package_name = 'softarm'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    include_package_data=True,
    package_data={package_name: ['data/*.yaml']},
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='softarm engineers',
    maintainer_email='softarm@softarm.example.org',
    description='The ROS-free core of softarm: PCC kinematics, estimation, trajectories, inverse kinematics, models and protocol codecs.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [

        ],
    },
)
