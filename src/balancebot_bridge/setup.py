"""Setup for the balancebot_bridge ament_python package."""

from glob import glob
from xml.etree import ElementTree

from setuptools import find_packages, setup

PACKAGE = 'balancebot_bridge'


def _description() -> str:
    """Return the one-line description from package.xml (single source of truth)."""
    return ElementTree.parse('package.xml').getroot().findtext('description').strip()


setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='balancebot developers',
    maintainer_email='balancebot@example.com',
    description=_description(),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'serial_bridge = balancebot_bridge.bridge_node:main',
            'sim_board = balancebot_bridge.sim_board:main',
        ],
    },
)
