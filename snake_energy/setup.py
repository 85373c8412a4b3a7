from setuptools import find_packages, setup

package_name = 'snake_energy'
setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    license='Apache-2.0',
    entry_points={'console_scripts': [
        'energy_monitor = snake_energy.energy_monitor_node:main',
        'record = snake_energy.record:main',
        'report = snake_energy.report:main',
    ]},
)
