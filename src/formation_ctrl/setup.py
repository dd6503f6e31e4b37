from setuptools import find_packages, setup

package_name = 'formation_ctrl'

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
    maintainer='Formation control maintainers',
    maintainer_email='maintainers@formation-ctrl.dev',
    description='Distributed formation control of unicycle robots (Sadowska et al.).',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'controller = formation_ctrl.ros.controller_node:main',
            'controller_group = formation_ctrl.ros.controller_group:main',
            'virtual_center = formation_ctrl.ros.virtual_center_node:main',
            'recorder = formation_ctrl.recording.recorder_node:main',
            'replayer = formation_ctrl.recording.replay_node:main',
            'perturb = formation_ctrl.ros.perturb_client:main',
            'observer = formation_ctrl.ros.observer_node:main',
            'viewer = formation_ctrl.recording.foxglove_bridge_node:main',
        ],
    },
)
