from glob import glob

from setuptools import find_packages, setup

package_name = 'vsa_arm'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'benchmarks']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml') + glob('config/*.xml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='vsa_arm developers',
    maintainer_email='dev@vsa-arm.invalid',
    description='Position/stiffness control suite for a 2-DOF antagonistic VSA arm',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'decoupler = vsa_arm_control.decoupler_node:main',
            'motor_pid = vsa_arm_control.motor_pid_node:main',
            'estimator = vsa_arm_control.estimator_node:main',
            'joint_sim = vsa_arm_sim.joint_sim_node:main',
            'hardware_bridge = vsa_arm_hw.hardware_bridge_node:main',
            'drive_sim = vsa_arm_sim.drive_sim_node:main',
            'vsa_arm_launch = vsa_arm_bringup.launch:main',
            'vsa_arm = vsa_arm_bringup.cli:main',
        ],
    },
)
