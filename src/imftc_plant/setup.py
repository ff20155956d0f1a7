from setuptools import find_packages, setup

package_name = 'imftc_plant'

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
    description='Induction-motor alpha-beta plant and current-sensor fault injector (core + nodes).',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'plant_node = imftc_plant.plant_node:main',
            'fault_injector_node = imftc_plant.fault_injector_node:main',
        ],
    },
)
