from glob import glob

from setuptools import find_packages, setup

package_name = 'flap_force_control'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/paths', glob('paths/*.csv')),
        ('share/' + package_name + '/launch', glob('launch/*.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='flap-force developers',
    maintainer_email='flap-force@example.com',
    description='Polishing-force control: AFSMC, PID and SMC controllers, setpoint '
                'generator, metrics, recorder and analysis tools.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'recorder = flap_force_control.nodes.recorder_node:main',
            'analyze_bag = flap_force_control.tools.analyze_bag:main',
            'cell_demo = flap_force_control.tools.cell_demo:main',
            'controller = flap_force_control.nodes.controller_node:main',
            'flap_param = flap_force_control.tools.param_cli:main',
            'metrics = flap_force_control.nodes.metrics_node:main',
            'setpoint_generator = flap_force_control.nodes.setpoint_node:main',
            'reproduce_paper = flap_force_control.tools.reproduce_paper:main',
            'tune_gains = flap_force_control.tools.tune_gains:main',
            'identify_plant = flap_force_control.tools.identify_plant:main',
        ],
    },
)
