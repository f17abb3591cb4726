from glob import glob

from setuptools import find_packages, setup

package_name = 'softarm_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/scenes', glob('scenes/*.yaml')),
    ],
    include_package_data=True,
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='softarm engineers',
    maintainer_email='softarm@softarm.example.org',
    description='softarm simulated hardware: a drop-in sim_hardware node, the Jrk emulator and a NatNet server.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'sim_hardware = softarm_sim.sim_hardware:main',
            'jrk_emulator = softarm_sim.jrk_emulator:main',
            'natnet_server = softarm_sim.natnet_server:main',
            'tic_emulator = softarm_sim.tic_emulator:main'
        ],
    },
)
