"""The suite cannot pass by skipping: under CI=true an unexpected skip fails the run.

The gate lives in the workspace conftest.py (ALLOWED_CI_SKIPS is its documented list).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

CONFTEST = Path(__file__).resolve().parents[1] / 'conftest.py'


def _run(tmp_path: Path, ci: str) -> subprocess.CompletedProcess[str]:
    shutil.copy(CONFTEST, tmp_path / 'conftest.py')
    (tmp_path / 'test_sample.py').write_text(
        'import pytest\n\n\ndef test_skips():\n    pytest.skip("no tool")\n\n\n'
        'def test_passes():\n    pass\n')
    env = {**os.environ, 'CI': ci}
    return subprocess.run([sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider',
                           str(tmp_path)], cwd=tmp_path, env=env, capture_output=True,
                          text=True, check=False, timeout=120)


@pytest.mark.parametrize(('ci', 'code'), [('true', 1), ('', 0)])
def test_an_unexpected_skip_fails_only_in_ci(tmp_path, ci, code):
    result = _run(tmp_path, ci)
    assert result.returncode == code, result.stdout[-2000:]
    assert ('unexpected skips' in result.stdout) is bool(ci)
