"""Workspace-wide pytest setup: DDS stays on loopback, each session on its own domain."""

import os

try:  # before any test module imports numpy (balancebot_sim.numerics: batched == scalar)
    from balancebot_sim.numerics import pin_numpy_dispatch

    pin_numpy_dispatch()
except ImportError:  # the workspace is not on the path (pytest outside tools/ros_env.sh)
    pass
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(10 + os.getpid() % 90))
os.environ.setdefault('MPLBACKEND', 'Agg')

try:  # property tests: no per-example deadline (a loaded 2-core CI host stalls for > 200 ms)
    from hypothesis import settings as _hypothesis_settings

    _hypothesis_settings.register_profile('balancebot', deadline=None)
    _hypothesis_settings.load_profile('balancebot')
except ImportError:  # hypothesis is a test-only dependency
    pass


#: Skips CI accepts, each with the reason it cannot run on a CI machine (node id prefix -> why).
#: Everything else that skips under CI=true fails the run: a suite must not pass by skipping.
ALLOWED_CI_SKIPS: dict[str, str] = {}

_IN_CI = os.environ.get('CI', '').lower() in ('1', 'true', 'yes')
_unexpected_skips: list[str] = []


def _allowed(nodeid: str) -> bool:
    return any(nodeid.startswith(prefix) for prefix in ALLOWED_CI_SKIPS)


def pytest_runtest_logreport(report):
    """Collect skipped tests that are not on :data:`ALLOWED_CI_SKIPS` (CI only)."""
    if _IN_CI and report.skipped and not hasattr(report, 'wasxfail') \
            and not _allowed(report.nodeid):
        _unexpected_skips.append(report.nodeid)


def pytest_collectreport(report):
    """A module-level skip (e.g. a failed importorskip) counts too."""
    if _IN_CI and report.skipped and not _allowed(report.nodeid):
        _unexpected_skips.append(report.nodeid or '<collection>')


def pytest_sessionfinish(session, exitstatus):
    """Under CI=true, unexpected skips turn a green run red (exit status 1)."""
    if _unexpected_skips and exitstatus == 0:
        session.exitstatus = 1


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    """Name the unexpected skips (CI only)."""
    if _unexpected_skips:
        terminalreporter.section('unexpected skips (CI=true: not on ALLOWED_CI_SKIPS)')
        for nodeid in _unexpected_skips:
            terminalreporter.line(nodeid)
