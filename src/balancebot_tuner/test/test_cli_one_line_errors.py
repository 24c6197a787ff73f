"""Every tuner CLI reports a bad argument as one line on stderr with exit code 2 (no usage)."""

from __future__ import annotations

import importlib

import pytest

CASES = [
    ('balancebot_tuner.evaluate', ['--controller', 'lqr', '--seeds', 'many']),
    ('balancebot_tuner.compare', ['--seeds', 'x']),
    ('balancebot_tuner.tune', ['--population', 'p']),
    ('balancebot_tuner.robustness', ['--controllers', 'lqr', '--out', '/tmp/x', '--workers', 'w']),
    ('balancebot_tuner.evaluate', ['--controller', 'lqr', '--engine', 'gpu']),
]


@pytest.mark.parametrize(('module', 'argv'), CASES)
def test_bad_argument_is_one_line_and_exit_2(module, argv, capsys):
    main = importlib.import_module(module).main
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert ': error: ' in err[0] and '--help' in err[0]
