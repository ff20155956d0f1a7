from setuptools import find_packages, setup

package_name = 'imftc_observers'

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
    description='Speed and flux observers: LO, EKF, MRAS (core, registry, lifecycle node).',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'observer_node = imftc_observers.observer_node:main',
        ],
        # the observer registry (imftc_observers.registry): name = module:OBSERVER
        'imftc.observers': [
            'lo = imftc_observers.luenberger:OBSERVER',
            'ekf = imftc_observers.ekf:OBSERVER',
            'mras = imftc_observers.mras:OBSERVER',
        ],
    },
)
