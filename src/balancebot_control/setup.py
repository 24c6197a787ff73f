"""Setup for the balancebot_control ament_python package."""

from glob import glob
from xml.etree import ElementTree

from setuptools import find_packages, setup

PACKAGE = 'balancebot_control'


def _description() -> str:
    """Return the one-line description from package.xml (single source of truth)."""
    return ElementTree.parse('package.xml').getroot().findtext('description').strip()


setup(
    name=PACKAGE,
    version='0.1.0',
    # data/ holds YAML files only: a data package, found through the module's __file__.
    packages=[*find_packages(exclude=['test']), PACKAGE + '.data'],
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', glob('config/*.yaml')),
    ],
    package_data={PACKAGE + '.data': ['*.yaml']},
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='balancebot developers',
    maintainer_email='balancebot@example.com',
    description=_description(),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'imu_filter = balancebot_control.imu_filter_node:main',
            'tilt_dflc = balancebot_control.branch_node:main_tilt',
            'wheel_dflc = balancebot_control.branch_node:main_wheel',
            'branch = balancebot_control.branch_node:main',
            'fusion = balancebot_control.fusion_node:main',
            'classical = balancebot_control.classical_node:main',
            'odometry = balancebot_control.odometry_node:main',
            'wheel_estimator = balancebot_control.wheel_estimator_node:main',
            'drive = balancebot_control.drive_node:main',
        ],
    },
)
