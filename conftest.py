"""Workspace-wide pytest setup: DDS stays on loopback, each session on its own domain."""

import os

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(10 + os.getpid() % 90))
os.environ.setdefault('MPLBACKEND', 'Agg')

try:  # property tests: no per-example deadline (a loaded 2-core CI host stalls for > 200 ms)
    from hypothesis import settings as _hypothesis_settings

    _hypothesis_settings.register_profile('balancebot', deadline=None)
    _hypothesis_settings.load_profile('balancebot')
except ImportError:  # hypothesis is a test-only dependency
    pass
