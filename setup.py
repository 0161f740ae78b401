from glob import glob

from setuptools import find_packages, setup

package_name = 'piezo_ros'

setup(
    name=package_name,
    version='0.2.0',
    packages=find_packages(exclude=['test', 'benchmarks']),
    package_data={'piezo_ros.nodes': ['*.xml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml') + glob('config/*.xacro')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools', 'numpy', 'numba', 'scipy', 'pyyaml', 'matplotlib', 'mcap',
                      'zstandard', 'lz4'],
    zip_safe=True,
    maintainer='piezo_ros maintainers',
    maintainer_email='maintainers@piezo-ros.example.org',
    description='A Bouc-Wen piezo stack stage as a ROS 2 device, with waveform and MCAP recorder',
    license='Apache-2.0',
    extras_require={'test': ['pytest', 'hypothesis', 'rosbags', 'mcap-ros2-support', 'flake8']},
    entry_points={
        'console_scripts': [
            'piezo_stage = piezo_ros.nodes.stage:main',
            'piezo_waveform = piezo_ros.nodes.waveform:main',
            'piezo_recorder = piezo_ros.nodes.recorder:main',
            'piezo_controller = piezo_ros.nodes.controller:main',
            'piezo_bag_recover = piezo_ros.cli.bag_recover:main',
            'piezo_experiment = piezo_ros.cli.experiment:main',
            'piezo_report = piezo_ros.cli.report:main',
            'piezo_identify = piezo_ros.cli.identify:main',
            'piezo_simulate = piezo_ros.cli.simulate:main',
        ],
        'pytest11': ['piezo_ros = piezo_ros.testing'],
    },
)
