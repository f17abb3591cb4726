from setuptools import find_packages, setup

package_name = 'softarm_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='softarm engineers',
    maintainer_email='softarm@softarm.example.org',
    description="rclpy plumbing shared by softarm's nodes: main (run), lifecycle and autostart, typed parameters, "
                "stamps, diagnostics, share paths, latched stops, and an executor and action client/server that "
                "work around rclpy 7.1 (Jazzy) bugs.",
    license='Apache-2.0',
)
