"""Setup for the balancebot_bringup ament_python package."""

from glob import glob
from xml.etree import ElementTree

from setuptools import find_packages, setup

PACKAGE = 'balancebot_bringup'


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
        ('share/' + PACKAGE + '/launch', glob('launch/*.launch.py')),
        ('share/' + PACKAGE + '/web', glob('web/*.html')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='balancebot developers',
    maintainer_email='balancebot@example.com',
    description=_description(),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'run_graph = balancebot_bringup.runners:main',
            'record = balancebot_bringup.recorder:main',
            'play = balancebot_bringup.play:main',
            'report = balancebot_bringup.report:main',
            'demo = balancebot_bringup.demo:main',
            'tune_service = balancebot_bringup.tune_service:main',
            'hil = balancebot_bringup.hil:main',
            'live_view = balancebot_bringup.live_view_node:main',
            'teleop_keyboard = balancebot_bringup.teleop_keyboard_node:main',
        ],
    },
)
