from glob import glob

from setuptools import find_packages, setup

package_name = 'snake_gait'
setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    # The gait map ships inside the Python package (loaded by its path).
    package_data={'snake_gait': ['config/*.yaml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    license='Apache-2.0',
    entry_points={'console_scripts': [
        'gait_node = snake_gait.gait_node:main',
        'energy_monitor = snake_energy.energy_monitor_node:main',
        'gait_tuner = snake_gait.tuner_node:main',
    ]},
)
