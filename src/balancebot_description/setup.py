"""Setup for the balancebot_description ament_python package."""

from glob import glob
from xml.etree import ElementTree

from setuptools import find_packages, setup

PACKAGE = 'balancebot_description'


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
        ('share/' + PACKAGE + '/config', [*glob('config/*.yaml'), *glob('config/*.rviz'),
                                          *glob('config/*.json')]),
        ('share/' + PACKAGE + '/urdf', glob('urdf/*.urdf')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='balancebot developers',
    maintainer_email='balancebot@example.com',
    description=_description(),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'description_publisher = balancebot_description.description_node:main',
        ],
    },
)
