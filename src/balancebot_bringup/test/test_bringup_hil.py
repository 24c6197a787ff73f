"""HIL balance test: the graph with serial_bridge in place of the plant balances case1.

The bringup graph runs one process per node (`make hil SCENARIO=case1`) against the simulated
board on a pty. Lockstep (each board step waits for the graph's answer, board time on /clock):
the result does not depend on the CPU load of the machine; the real-time run is measured too.
"""

from __future__ import annotations

import json

import pytest

pytest.importorskip('rclpy')

from balancebot_bridge.sim_board import LinkFaults
from balancebot_bringup.hil import run_hil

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
    # Armed explicitly by the runner (the board boots disarmed), once; disarmed at shutdown.
    assert board['arms'] == 1 and board['pwm_frames'] >= 1000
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


def test_hil_drives_the_drive_scenario_through_the_serial_link() -> None:
    """torque.z -> left/right PWM -> the simulated board turns; drive metrics on board time.

    A robot that stood still would score 0.245 m/s and 15.0 deg/s on this profile (the commands'
    RMS over the scored samples); lqr measured 0.101 m/s and 1.13 deg/s here, 0.111 m/s and
    0.56 deg/s in the core runner (seed 0).
    """
    result = run_hil('drive', 'lqr', runner='one', timeout_s=150.0, mode='lockstep')
    assert result['fell'] == 0
    assert result['velocity_rmse_mps']['n'] == 1
    assert result['velocity_rmse_mps']['mean'] < 0.15
    assert result['yaw_rate_rmse_dps']['mean'] < 5.0


@pytest.mark.parametrize(('diagnostics', 'released'), [
    ({'imu_subscribers': '1', 'joint_state_subscribers': '2', 'command_publishers': '1'}, True),
    ({'imu_subscribers': '1', 'joint_state_subscribers': '1', 'command_publishers': '1'}, False),
    ({'imu_subscribers': '1', 'joint_state_subscribers': '2'}, False),
    ({}, False),
    ({'imu_subscribers': 'x', 'joint_state_subscribers': '2', 'command_publishers': '1'}, False),
])
def test_release_waits_for_the_bridge_to_match_every_endpoint_on_the_graph(diagnostics, released):
    from balancebot_bringup.hil import _bridge_matched

    graph = _Graph({'imu/data_raw': 1, 'joint_states': 2}, {'wheel_torque_cmd': 1})
    assert _bridge_matched(graph, diagnostics) is released
    # Nothing on the graph yet (the monitor has not discovered the nodes): never matched.
    assert not _bridge_matched(_Graph({}, {}), diagnostics)


@pytest.mark.slow
@pytest.mark.parametrize('seed', [0, 1])
def test_corrupted_link_keeps_balancing(seed: int) -> None:
    """The graph (one process per node, LQR) balances case1 while the pty corrupts bytes.

    Lockstep board (a lost frame or command: the previous PWM is held for that period after
    100 ms of waiting), so that the outcome depends on the link faults, not on the CPU load of
    this shared machine (real-time figures: docs/serial-protocol.md).
    """
    # Per 38-byte sensor frame: 3.8 % hit by a bit flip, 1.9 % lose a byte, 2 % get a garbage
    # burst glued in front (which also costs that frame): ~8 % of the frames, both directions.
    faults = LinkFaults(bit_flip_per_byte=1e-3, drop_per_byte=5e-4, garbage_per_frame=0.02)
    result = run_hil('case1', 'lqr', seed, tx_faults=faults, rx_faults=faults,
                     fault_seed=100 + seed, timeout_s=200.0, mode='lockstep',
                     lockstep_timeout_s=0.1)
    link, board = result['link'], result['board']
    inj = board['injected']
    print(f'seed {seed}: injected board->host {inj["corrupted_frames_tx"]} frames + '
          f'{inj["garbage_bursts_tx"]} garbage bursts, host->board {inj["corrupted_frames_rx"]} '
          f'frames; bridge rejected {link["rejected_frames"]} (crc {link["crc_errors"]}), '
          f'dropped seq {link["dropped_seq"]}; board rejected {board["rx_rejected_frames"]}; '
          f'late commands {board["late_commands"]}; fell {result["fell"]}, tilt rmse '
          f'{result["tilt_rmse_deg"]["mean"]:.2f} deg, peak after the impulse '
          f'{result["peak_after_impulse_deg"]["mean"]:.2f} deg')
    assert result['fell'] == 0  # still balancing: no fall over the episode, impulse included
    assert inj['corrupted_frames_tx'] > 20 and inj['corrupted_frames_rx'] > 5
    assert link['rejected_frames'] > 0 and link['crc_errors'] > 0
    assert board['rx_rejected_frames'] > 0
    # Every corrupted frame is rejected and shows as a seq gap; a garbage burst glued in front
    # of a frame, or a hit delimiter (two frames merge), costs at most one more frame. Nothing
    # corrupted was published (decoder CRC).
    assert inj['corrupted_frames_tx'] - 2 <= link['dropped_seq'] <= (
        inj['corrupted_frames_tx'] + inj['garbage_bursts_tx'] + inj['delimiters_hit_tx'])


def test_rt_priority_is_refused_outside_the_realtime_multi_process_run() -> None:
    from balancebot_bringup.hil import HilError

    with pytest.raises(HilError, match='rt_priority is for --mode realtime'):
        run_hil('case1', 'lqr', mode='lockstep', rt_priority=10)
    with pytest.raises(HilError, match='rt_priority is for --mode realtime'):
        run_hil('case1', 'lqr', mode='realtime', runner='one', rt_priority=10)
