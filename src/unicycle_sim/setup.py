from setuptools import find_packages, setup

package_name = 'unicycle_sim'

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
    description='Kinematic unicycle simulator for the formation-control stack.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'unicycle_sim = unicycle_sim.sim_node:main',
        ],
    },
)
