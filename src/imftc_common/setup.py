from setuptools import find_packages, setup

package_name = 'imftc_common'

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
    maintainer='imftc engineers',
    maintainer_email='eng@imftc.dev',
    description='Topic contract, QoS, message packing, scenario schema, lockstep runtime and MCAP I/O shared by every imftc node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
        ],
    },
)
