"""Fault bench: the real-time HIL (simulated board, multi-process graph) under injected faults.

    python bench/hil_faults.py --runs 20                  # every fault class, 20 runs each
    python bench/hil_faults.py --classes fusion_stall_0.4 --runs 5 --json out.json

Fault classes (injected once, ``--inject-at`` s after the release, default 4.0: after case1's
impulse at 2 s has settled):

* ``none``              : no fault (the reference for the same machine load);
* ``subscriber``        : a new process subscribes to ``imu/data_raw`` and ``joint_states``
                          (what ``ros2 bag record`` / ``ros2 topic echo`` do) and stays;
* ``fusion_stall_0.4`` / ``fusion_stall_1.0`` : SIGSTOP of the fusion process for 0.4 / 1.0 s
                          (``classical`` with ``--controller lqr|pid``: the node that publishes
                          ``wheel_torque_cmd``);
* ``bridge_stall_0.3``  : SIGSTOP of the serial_bridge node process for 0.3 s (its link runs in
                          its own process, which is not stopped: item 2 of issue 11);
* ``usb_cut_0.5``       : the board's port disappears for 0.5 s (unplug/replug). The bridge
                          reconnects and configures the board, which comes back DISARMED
                          (motors off); the bench then re-arms through ``serial_bridge/arm``
                          and reports whether that worked. A fall is expected here: a real board
                          resets on reconnect, and nothing re-arms it implicitly.

Per run: fell, the board's hold-mode counts (entries, hand-backs, timeouts, periods in hold),
late commands (no answer within 0.9 Ts), watchdog trips, tilt RMSE, control latency p99,
``board_host_silent_events`` (the board heard no heartbeat for 0.5 s). Summary per class.
Real-time figures depend on the machine's load: report them with the load (printed).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from typing import Any

CLASSES = ('none', 'subscriber', 'fusion_stall_0.4', 'fusion_stall_1.0', 'bridge_stall_0.3',
           'usb_cut_0.5')


def _child_subscriber(seconds: float) -> int:
    """A late ROS process: subscribes to the bridge's two sensor topics for ``seconds``."""
    import rclpy
    from rclpy.node import Node
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Imu, JointState

    rclpy.init()
    node = Node('late_subscriber')
    count = [0]
    node.create_subscription(Imu, 'imu/data_raw', lambda _m: count.__setitem__(0, count[0] + 1),
                             qos_profile_sensor_data)
    node.create_subscription(JointState, 'joint_states', lambda _m: None,
                             qos_profile_sensor_data)
    from rclpy.executors import ExternalShutdownException

    end = time.monotonic() + seconds
    try:
        while time.monotonic() < end and rclpy.ok():
            rclpy.spin_once(node, timeout_sec=0.05)
    except (ExternalShutdownException, KeyboardInterrupt):
        pass   # terminated by the bench at the end of the run
    print(json.dumps({'late_subscriber_imu_messages': count[0]}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


class Injector:
    """The ``on_tick`` hook of run_hil for one fault class."""

    def __init__(self, kind: str, inject_at: float) -> None:
        self.kind = kind
        self.inject_at = inject_at
        self.state = 'waiting'
        self.t_start = 0.0
        self.children: list[subprocess.Popen[str]] = []
        self.stopped_pid: int | None = None

    def duration(self) -> float:
        return float(self.kind.rsplit('_', 1)[1]) if self.kind[-1].isdigit() else 0.0

    def __call__(self, t: float, ctx: Any) -> None:
        notes = ctx.notes
        if self.state == 'waiting' and t >= self.inject_at:
            self.t_start = time.monotonic()
            notes['fault'] = self.kind
            notes['injected_at_s'] = round(t, 3)
            if self.kind == 'subscriber':
                self.children.append(subprocess.Popen(
                    [sys.executable, __file__, '--child-subscriber', '30'],
                    stdout=subprocess.PIPE, text=True))
                self.state = 'done'
            elif self.kind.startswith(('fusion_stall', 'bridge_stall')):
                # fusion publishes wheel_torque_cmd; the LQR/PID graph has the classical node
                name = ('serial_bridge' if self.kind.startswith('bridge')
                        else 'fusion' if 'fusion' in ctx.graph.procs else 'classical')
                notes['stopped_node'] = name
                self.stopped_pid = ctx.graph.procs[name].pid
                os.kill(self.stopped_pid, signal.SIGSTOP)
                self.state = 'stopped'
            elif self.kind.startswith('usb_cut'):
                notes['disarms_before'] = ctx.board.stats.disarms
                ctx.board.unplug()
                self.state = 'unplugged'
            else:
                self.state = 'done'
        elif self.state == 'stopped' and time.monotonic() - self.t_start >= self.duration():
            os.kill(self.stopped_pid, signal.SIGCONT)
            notes['stopped_for_s'] = round(time.monotonic() - self.t_start, 3)
            self.stopped_pid = None
            self.state = 'done'
        elif self.state == 'unplugged' and time.monotonic() - self.t_start >= self.duration():
            ctx.board.replug()
            notes['unplugged_for_s'] = round(time.monotonic() - self.t_start, 3)
            self.state = 'rearm'
        elif self.state == 'rearm':
            board = ctx.board
            # The bridge reconnects and configures the board, which disarms: then re-arm.
            if board.configured and board.stats.disarms > notes['disarms_before']:
                notes['motors_off_after_reconnect'] = bool(board.applied_pwm == (0, 0)
                                                          and not board.armed)
                t0 = time.monotonic()
                notes['rearmed'] = bool(ctx.arm(5.0))
                notes['rearm_call_s'] = round(time.monotonic() - t0, 3)
                notes['rearm_after_cut_s'] = round(time.monotonic() - self.t_start, 3)
                self.state = 'done'

    def cleanup(self) -> None:
        if self.stopped_pid is not None:
            os.kill(self.stopped_pid, signal.SIGCONT)
        for child in self.children:
            child.terminate()
            try:
                child.wait(timeout=5)
            except subprocess.TimeoutExpired:
                child.kill()


def one_run(kind: str, seed: int, args: argparse.Namespace) -> dict[str, Any]:
    from balancebot_bringup.hil import HilError, run_hil

    inj = Injector(kind, args.inject_at)
    t0 = time.monotonic()
    try:
        res = run_hil(args.scenario, args.controller, seed, runner='multi', mode='realtime',
                      timeout_s=args.timeout, on_tick=inj, rt_priority=args.rt_priority)
    except HilError as exc:
        return {'class': kind, 'seed': seed, 'error': str(exc)[:400],
                'wall_s': round(time.monotonic() - t0, 1)}
    finally:
        inj.cleanup()
    b, link = res['board'], res['link']
    return {
        'class': kind, 'seed': seed, 'fell': bool(res['fell']), 'fall_k': b.get('fall_k'),
        'tilt_rmse_deg': res['tilt_rmse_deg']['mean'],
        'hold_entries': b['hold_entries'], 'hold_handbacks': b['hold_handbacks'],
        'hold_timeouts': b['hold_timeouts'], 'hold_periods': b['hold_periods'],
        'late_commands': b['late_commands'], 'periods': b['sensor_frames'],
        'watchdog_trips': b['watchdog_trips'], 'tilt_trips': b['tilt_trips'],
        'disarms': b['disarms'], 'arms': b['arms'],
        'control_latency_ms_p99': link.get('control_latency_ms_p99'),
        'board_host_silent_events': link.get('board_host_silent_events'),
        'stale_command_events': link.get('stale_command_events'),
        'hook': res.get('hook', {}), 'wall_s': round(time.monotonic() - t0, 1),
        'load_1min': os.getloadavg()[0],
    }


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for kind in dict.fromkeys(r['class'] for r in rows):
        rs = [r for r in rows if r['class'] == kind and 'error' not in r]
        errs = [r for r in rows if r['class'] == kind and 'error' in r]
        if not rs:
            out[kind] = {'runs': 0, 'errors': len(errs)}
            continue
        periods = sum(r['periods'] for r in rs)
        out[kind] = {
            'runs': len(rs), 'errors': len(errs), 'falls': sum(r['fell'] for r in rs),
            'runs_with_hold': sum(r['hold_entries'] > 0 for r in rs),
            'hold_entries': sum(r['hold_entries'] for r in rs),
            'hold_handbacks': sum(r['hold_handbacks'] for r in rs),
            'hold_timeouts': sum(r['hold_timeouts'] for r in rs),
            'late_command_rate': round(sum(r['late_commands'] for r in rs) / max(periods, 1), 4),
            'watchdog_trips': sum(r['watchdog_trips'] for r in rs),
            'host_silent_events': sum(r['board_host_silent_events'] or 0 for r in rs),
            'rearmed': sum(bool(r['hook'].get('rearmed')) for r in rs)
            if kind.startswith('usb_cut') else None,
            'motors_off_after_reconnect': sum(bool(r['hook'].get('motors_off_after_reconnect'))
                                              for r in rs) if kind.startswith('usb_cut') else None,
            'load_1min': [round(r['load_1min'], 1) for r in rs],
        }
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--runs', type=int, default=20, help='runs per fault class')
    ap.add_argument('--classes', default=','.join(CLASSES))
    ap.add_argument('--controller', default='mjaya-dflc')
    ap.add_argument('--scenario', default='case1')
    ap.add_argument('--inject-at', type=float, default=4.0)
    ap.add_argument('--timeout', type=float, default=150.0)
    ap.add_argument('--first-seed', type=int, default=0)
    ap.add_argument('--json', default=None, help='write all rows and the summary here')
    ap.add_argument('--rt-priority', type=int, default=None,
                    help='node processes and the simulated board on SCHED_FIFO (chrt -f N)')
    ap.add_argument('--child-subscriber', type=float, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child_subscriber is not None:
        return _child_subscriber(args.child_subscriber)
    kinds = [k for k in args.classes.split(',') if k]
    bad = [k for k in kinds if k not in CLASSES]
    if bad or args.runs < 1:
        print(f'hil_faults: unknown class(es) {bad} (choose from {CLASSES}) or --runs < 1',
              file=sys.stderr)
        return 2
    rows: list[dict[str, Any]] = []
    # Interleaved (class by class within each seed) so that a change of the machine's load
    # during the bench spreads over all classes.
    for i in range(args.runs):
        for kind in kinds:
            row = one_run(kind, args.first_seed + i, args)
            rows.append(row)
            print(json.dumps(row, default=str), flush=True)
            if args.json:
                with open(args.json, 'w') as fh:
                    json.dump({'rows': rows, 'summary': summarize(rows)}, fh, indent=1,
                              default=str)
    print(json.dumps(summarize(rows), indent=1, default=str))
    return 0


if __name__ == '__main__':
    sys.exit(main())
