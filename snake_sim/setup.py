from glob import glob

from setuptools import find_packages, setup

package_name = 'snake_sim'
setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    license='Apache-2.0',
    entry_points={'console_scripts': [
        'simulate = snake_sim.simulate:main',
        'sim_node = snake_sim.sim_node:main',
        'record = snake_energy.record:main',
        'report = snake_energy.report:main',
        'study = snake_sim.study:main',
        'terrain_estimator = snake_sim.terrain_node:main',
    ],
        # The module emulator's hardware-in-the-loop body (snake_hw_bridge loads it by name).
        'snake_hw_bridge.emulator_bodies': [
            'dynamics = snake_sim.emulator_body:dynamics_body',
        ]},
)
