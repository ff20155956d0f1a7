from setuptools import find_packages, setup

package_name = 'imftc_bringup'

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
    description='Monolithic reference simulator, MCAP recorder and replayer, observer swap tool and comparison report.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'sim = imftc_bringup.sim:main',
            'recorder_node = imftc_bringup.recorder_node:main',
            'container = imftc_bringup.container:main',
            'replayer_node = imftc_bringup.replayer_node:main',
            'swap_observer = imftc_bringup.swap:main',
            'report = imftc_bringup.report:main',
            'foxglove_bridge = imftc_bringup.foxglove_bridge_node:main',
            'bag_recover = imftc_bringup.bag_recover:main',
        ],
    },
)
