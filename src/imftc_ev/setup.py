from setuptools import find_packages, setup

package_name = 'imftc_ev'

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
    description='Electric-vehicle longitudinal dynamics and driver speed reference (core + node).',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'ev_node = imftc_ev.ev_node:main',
        ],
    },
)
