from glob import glob

from setuptools import find_packages, setup

package_name = 'snake_hw_bridge'
setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml', 'snake_hw_bridge/dbc/snake_modules.dbc']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    package_data={package_name: ['dbc/*.dbc']},
    install_requires=['setuptools'],
    zip_safe=False,
    license='Apache-2.0',
    entry_points={'console_scripts': [
        'bridge_node = snake_hw_bridge.bridge_node:main',
        'module_emulator = snake_hw_bridge.emulator_node:main',
        'bridge_loopback = snake_hw_bridge.loopback_node:main',
    ]},
)
