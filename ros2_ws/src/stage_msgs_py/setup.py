from setuptools import find_packages, setup

package_name = 'stage_msgs_py'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=True,
    maintainer='STAGE team',
    maintainer_email='stage@example.org',
    description='STAGE wire contract: topic names, QoS profiles, validated codecs over std_msgs/String.',
    license='Apache-2.0',
)
