"""A plain ``colcon build`` (no ``--symlink-install``) works from outside the source tree.

One build per module (fixture :func:`plain`): the workspace into a temporary build/install
prefix with the venv's colcon, the environment of ``tools/ros_env.sh`` minus the repo's own
``install/`` overlay plus the temporary one. Then, with the working directory in a temporary
folder and the source tree nowhere on ``sys.path``:

* the packages, their data (learning rates, scenarios, config) and the launch files come from
  the temporary install; ``mjaya-dflc`` builds from the installed learning-rate files and the
  installed ``evaluate`` balances case1 with it;
* every installed executable (``<prefix>/<pkg>/lib/<pkg>/<exe>``, what ``ros2 run`` starts)
  comes up: node executables until their node is on the (loopback) graph with the service
  their constructor creates last, then SIGINT and exit code 0 without a traceback; the
  simulated board until it prints its pty; every CLI prints ``--help``.

These are the pip-only equivalents of the README's "Full ROS 2 install" commands.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

pytestmark = [pytest.mark.slow, pytest.mark.ros]

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / 'src'
#: Node executables -> what shows the constructor finished: a service (``~/name``) or a log text.
NODES = {
    'plant': '~/reset', 'imu_filter': '~/reset', 'tilt_dflc': '~/reset',
    'wheel_dflc': '~/reset', 'branch': '~/reset', 'fusion': '~/reset', 'classical': '~/reset',
    'tuner': '~/cancel', 'serial_bridge': 'log:serial bridge on', 'odometry': '~/reset',
    'description_publisher': 'log:robot_description published', 'live_view': 'log:live view on',
    'wheel_estimator': '~/reset', 'drive': '~/reset',
}
#: Long-running non-node executables -> the line they print once up.
SERVICES = {'sim_board': 'simulated board on'}
STARTUP_TIMEOUT_S = 240.0   # 13 node processes on 2 loaded cores


def _entry_points() -> set[tuple[str, str]]:
    """(package, executable) of every console_scripts entry in src/*/setup.py."""
    found = set()
    for setup in SRC.glob('*/setup.py'):
        for name in re.findall(r"'(\w+) = [\w.]+:\w+'", setup.read_text()):
            found.add((setup.parent.name, name))
    return found


def _strip_repo(value: str) -> str:
    repo = (str(ROOT / 'install'), str(ROOT / 'build'))
    return os.pathsep.join(p for p in value.split(os.pathsep)
                           if p and not p.startswith(repo))


class Plain:
    """The temporary install: ``prefix`` and the environment that uses it (and not the repo's)."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.prefix = root / 'install'
        self.cwd = root / 'cwd'
        self.cwd.mkdir()
        base = {k: _strip_repo(v) if k.endswith('PATH') else v for k, v in os.environ.items()}
        base.pop('PYTHONSAFEPATH', None)
        build = subprocess.run(
            [sys.executable, '-m', 'colcon', '--log-base', str(root / 'log'), 'build',
             '--base-paths', str(SRC), '--build-base', str(root / 'build'),
             '--install-base', str(self.prefix), '--event-handlers', 'console_direct-'],
            cwd=root, env=base, capture_output=True, text=True, timeout=900, check=False)
        assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
        # e.g. a data folder installed as an unlisted package (a future setuptools drops it)
        assert 'SetuptoolsDeprecationWarning' not in build.stdout + build.stderr
        dump = subprocess.run(
            ['bash', '-c', f'set +u; . "{self.prefix}/setup.bash" && env -0'], env=base,
            capture_output=True, check=True, timeout=60)
        self.env = dict(line.split('=', 1) for line in
                        dump.stdout.decode().split('\0') if '=' in line)

    def exe(self, package: str, name: str) -> Path:
        return self.prefix / package / 'lib' / package / name

    def python(self, code: str, timeout: float = 300.0) -> subprocess.CompletedProcess:
        """Run ``code`` with the install's environment, from the temporary working folder."""
        return subprocess.run([sys.executable, '-c', code], cwd=self.cwd, env=self.env,
                              capture_output=True, text=True, timeout=timeout, check=False)

    def start(self, cmd: list[str], log: Path) -> subprocess.Popen:
        with log.open('w') as out:
            return subprocess.Popen(cmd, cwd=self.cwd, env=self.env, stdout=out,
                                    stderr=subprocess.STDOUT)


@pytest.fixture(scope='module')
def plain(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Plain]:
    # Children inherit an ignored SIGINT (pytest started as a shell's background job): handle it
    # here, so that exec gives them the default disposition and SIGINT reaches them.
    previous = signal.getsignal(signal.SIGINT)
    if previous == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield Plain(tmp_path_factory.mktemp('plain_install'))
    finally:
        signal.signal(signal.SIGINT, previous)


def test_every_entry_point_is_installed_and_classified(plain):
    installed = {(p.parent.parent.parent.name, p.name)
                 for p in plain.prefix.glob('*/lib/*/*') if p.is_file()
                 and p.parent.name == p.parent.parent.parent.name}
    assert installed == _entry_points()
    names = {name for _, name in installed}
    # Every executable is checked below: a node, a long-running service, or a CLI with --help.
    assert set(NODES) | set(SERVICES) <= names


def test_packages_data_and_launch_files_come_from_the_install(plain):
    code = """
import json, sys
import balancebot_control, balancebot_control.learning as learning
from balancebot_sim import scenario
from balancebot_bringup import graph, runners
out = {
    'file': balancebot_control.__file__,
    'path': sys.path,
    'default_eta': str(learning.DEFAULT_ETA_FILE), 'tuned_eta': str(learning.TUNED_ETA_FILE),
    'scenarios': scenario.scenario_names(), 'scenario_dir': str(scenario.SCENARIO_DIR),
    'config': {p: str(graph.package_config_dir(p)) for p in
               ('balancebot_sim', 'balancebot_control', 'balancebot_bridge',
                'balancebot_tuner', 'balancebot_bringup')},
    'executables': sorted({str(runners.executable_path(s.package, s.executable))
                           for source in ('sim', 'serial') for c in ('mjaya-dflc', 'lqr')
                           for s in graph.build_graph(graph.GraphConfig(
                               source=source, mode='realtime', controller=c))}),
    'resolved': graph.resolve_controller('mjaya-dflc'),
}
print(json.dumps(out))
"""
    result = plain.python(code)
    assert result.returncode == 0, result.stderr[-3000:]
    got = json.loads(result.stdout)
    prefix = str(plain.prefix)
    assert got['file'].startswith(prefix)
    assert not any(p.startswith(str(SRC)) for p in got['path'])
    for key in ('default_eta', 'tuned_eta', 'scenario_dir'):
        assert got[key].startswith(prefix) and Path(got[key]).exists(), key
    assert {'case1', 'case2', 'experiment'} <= set(got['scenarios'])
    for package, folder in got['config'].items():
        assert folder == str(plain.prefix / package / 'share' / package / 'config'), package
    assert got['executables'] and all(e.startswith(prefix) for e in got['executables'])
    name, options, note = got['resolved']
    assert name == 'mjaya-dflc' and note == ''
    assert options['eta_file'] == got['tuned_eta']
    launch = plain.prefix / 'balancebot_bringup' / 'share' / 'balancebot_bringup' / 'launch'
    assert sorted(p.name for p in launch.glob('*.launch.py')) == sorted(
        p.name for p in (SRC / 'balancebot_bringup' / 'launch').glob('*.launch.py'))


def test_mjaya_dflc_builds_and_balances_from_the_installed_data(plain):
    code = """
import math
from balancebot_control.interfaces import Observation, Reference
from balancebot_control.registry import make_controller
from balancebot_sim.scenario import load_scenario
c = make_controller('mjaya-dflc', load_scenario('case1'))
c.reset()
u = c.compute(Observation(0.0, 0.0, 0.0, math.radians(5.0), 0.0), Reference())
print(c.name, u)
"""
    result = plain.python(code)
    assert result.returncode == 0, result.stderr[-3000:]
    name, u = result.stdout.split()
    assert name == 'mjaya-dflc' and math.isfinite(float(u))
    evaluate = subprocess.run(
        [str(plain.exe('balancebot_tuner', 'evaluate')), '--controller', 'mjaya-dflc',
         '--scenario', 'case1', '--seeds', '1', '--json'],
        cwd=plain.cwd, env=plain.env, capture_output=True, text=True, timeout=600, check=False)
    assert evaluate.returncode == 0, evaluate.stderr[-3000:]
    assert json.loads(evaluate.stdout)['fell'] == 0


def test_every_node_executable_comes_up_and_stops_on_sigint(plain, tmp_path):
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    namespace = f'/plain_install_{os.getpid()}'
    procs: dict[str, tuple[subprocess.Popen, Path]] = {}
    try:
        for exe in NODES:
            package = next(p for p, n in _entry_points() if n == exe)
            cmd = [str(plain.exe(package, exe)), '--ros-args', '-r', f'__ns:={namespace}',
                   '-r', f'__node:={exe}']
            if exe == 'serial_bridge':   # never a real device
                cmd += ['-p', f'port:={tmp_path / "no_board"}']
            if exe == 'live_view':       # any free port, not the default 8765
                cmd += ['-p', 'port:=0']
            log = tmp_path / f'{exe}.log'
            procs[exe] = (plain.start(cmd, log), log)
        context = Context()
        rclpy.init(context=context)
        probe = Node('plain_install_probe', context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(probe)
        try:
            up = _wait_up(probe, executor, namespace, procs)
        finally:
            executor.shutdown()
            probe.destroy_node()
            rclpy.try_shutdown(context=context)
        assert sorted(up) == sorted(NODES), {
            n: log.read_text()[-1500:] for n, (_, log) in procs.items() if n not in up}
    finally:
        codes = _interrupt(procs)
    for exe, (_, log) in procs.items():
        text = log.read_text()
        assert codes[exe] == 0, f'{exe}: exit {codes[exe]}\n{text[-2000:]}'
        assert 'Traceback' not in text, f'{exe}:\n{text[-2000:]}'


def _wait_up(probe, executor, namespace: str, procs) -> set[str]:
    """Spin until every node's ready marker shows (or a process died / the timeout)."""
    end = time.monotonic() + STARTUP_TIMEOUT_S
    up: set[str] = set()
    while time.monotonic() < end and len(up) < len(NODES):
        executor.spin_once(timeout_sec=0.2)
        names = {(ns, n) for n, ns in probe.get_node_names_and_namespaces()}
        services = {name for name, _ in probe.get_service_names_and_types()}
        for exe, marker in NODES.items():
            _, log = procs[exe]
            if exe in up or (namespace, exe) not in names:
                continue
            if marker.startswith('log:'):
                ready = marker[4:] in log.read_text()
            else:
                ready = f'{namespace}/{exe}/{marker[2:]}' in services
            if ready:
                up.add(exe)
        if any(p.poll() is not None for p, _ in procs.values()):
            break
    return up


def _interrupt(procs) -> dict[str, int | None]:
    for proc, _ in procs.values():
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    codes: dict[str, int | None] = {}
    for exe, (proc, _) in procs.items():
        try:
            codes[exe] = proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            codes[exe] = None
    return codes


def test_the_simulated_board_comes_up_and_stops_on_sigint(plain, tmp_path):
    log = tmp_path / 'sim_board.log'
    proc = plain.start([str(plain.exe('balancebot_bridge', 'sim_board')), '--scenario', 'case1'],
                       log)
    try:
        end = time.monotonic() + 120.0
        while (time.monotonic() < end and proc.poll() is None
               and SERVICES['sim_board'] not in log.read_text()):
            time.sleep(0.2)
        assert SERVICES['sim_board'] in log.read_text(), log.read_text()[-2000:]
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=60)
    assert code == 0, log.read_text()[-2000:]
    assert 'Traceback' not in log.read_text()


def test_every_cli_prints_its_help(plain, tmp_path):
    clis = sorted((p, n) for p, n in _entry_points() if n not in NODES and n not in SERVICES)
    assert clis
    procs = {n: plain.start([str(plain.exe(p, n)), '--help'], tmp_path / f'{n}.log')
             for p, n in clis}
    for name, proc in procs.items():
        code = proc.wait(timeout=300)
        text = (tmp_path / f'{name}.log').read_text()
        assert code == 0, f'{name}: exit {code}\n{text[-2000:]}'
        assert text.startswith('usage:') and name in text.splitlines()[0], text[:500]
