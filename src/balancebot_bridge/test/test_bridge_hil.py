"""HIL balance test: the graph with serial_bridge in place of the plant balances case1.

The bringup graph runs one process per node (`make hil SCENARIO=case1`) against the simulated
board on a pty. Lockstep (each board step waits for the graph's answer, board time on /clock):
the result does not depend on the CPU load of the machine; the real-time run is measured too.
"""

from __future__ import annotations

import json

import pytest

pytest.importorskip('rclpy')
pytest.importorskip('balancebot_bringup.runners')

from balancebot_bridge.hil import run_hil

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_hil_graph_balances_case1_through_the_serial_link() -> None:
    result = run_hil('case1', 'mjaya-dflc', runner='multi', timeout_s=150.0, mode='lockstep')
    print(json.dumps({k: result[k] for k in ('fell', 'tilt_rmse_deg', 'peak_after_impulse_deg',
                                             'u_rms_nm', 'link', 'board')}, default=str))
    assert result['fell'] == 0
    assert result['tilt_rmse_deg']['n'] == 1 and result['tilt_rmse_deg']['mean'] < 5.0
    link, board = result['link'], result['board']
    assert link['sensor_frames'] >= 1000 and link['commands'] >= 1000
    assert link['crc_errors'] == 0 and link['rejected_frames'] == 0
    assert link['dropped_seq'] == 0 and link['unmatched_commands'] == 0
    assert board['rx_rejected_frames'] == 0 and board['watchdog_trips'] == 0
    assert link['rtt_ms_p50'] is not None and link['control_latency_ms_p99'] is not None
    # A /diagnostics snapshot from while the board streamed (lockstep: the graph's pace).
    assert link['frame_rate_hz_during_episode'] > 0.0
    assert link['diagnostic_message_during_episode'] != 'not configured'
    # The bridge's own view of the DDS matching (the release waited for it).
    assert link['imu_subscribers'] >= 1 and link['joint_state_subscribers'] >= 1
    assert link['command_publishers'] >= 1
    # The same JSON object as `python -m balancebot_tuner.evaluate --json`, plus link/board.
    for key in ('controller', 'scenario', 'seeds', 'fell', 'tilt_rmse_deg', 'settling_time_s',
                'effort_integral_nms', 'step_time_us', 'episode_wall_s'):
        assert key in result


class _Graph:
    """The two graph queries of the HIL monitor node, with fixed counts."""

    def __init__(self, subscribers: dict[str, int], publishers: dict[str, int]) -> None:
        self._subs, self._pubs = subscribers, publishers

    def count_subscribers(self, topic: str) -> int:
        return self._subs.get(topic, 0)

    def count_publishers(self, topic: str) -> int:
        return self._pubs.get(topic, 0)


@pytest.mark.parametrize(('diagnostics', 'released'), [
    ({'imu_subscribers': '1', 'joint_state_subscribers': '2', 'command_publishers': '1'}, True),
    ({'imu_subscribers': '1', 'joint_state_subscribers': '1', 'command_publishers': '1'}, False),
    ({'imu_subscribers': '1', 'joint_state_subscribers': '2'}, False),
    ({}, False),
    ({'imu_subscribers': 'x', 'joint_state_subscribers': '2', 'command_publishers': '1'}, False),
])
def test_release_waits_for_the_bridge_to_match_every_endpoint_on_the_graph(diagnostics, released):
    from balancebot_bridge.hil import _bridge_matched

    graph = _Graph({'imu/data_raw': 1, 'joint_states': 2}, {'wheel_torque_cmd': 1})
    assert _bridge_matched(graph, diagnostics) is released
    # Nothing on the graph yet (the monitor has not discovered the nodes): never matched.
    assert not _bridge_matched(_Graph({}, {}), diagnostics)
