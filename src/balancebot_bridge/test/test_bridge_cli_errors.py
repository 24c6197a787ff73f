"""``sim_board`` errors are ONE line on stderr (``sim_board: error: ...``) and exit code 2."""

from __future__ import annotations

import pytest

from balancebot_bridge import sim_board


@pytest.mark.parametrize(('argv', 'expected'), [
    (['--scenario', 'nope'], "scenario 'nope'"),
    (['--mode', 'fast'], "invalid choice: 'fast'"),
    (['--link', '/nonexistent_dir/board'], 'cannot create the port link /nonexistent_dir/board'),
])
def test_sim_board_error_is_one_line_and_exit_code_2(argv, expected, capsys):
    try:
        code = sim_board.main(argv)
    except SystemExit as exc:   # argparse errors exit through the parser
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.splitlines()) == 1 and err.startswith('sim_board: error: '), err
    assert expected in err and 'Traceback' not in err
