"""Installed data files of a package, else the same file in its source tree (no rclpy).

One lookup for every package's ``share/`` data (config YAML, URDF, web page): a colcon install
(plain or ``--symlink-install``) is found through the ament index; a source checkout on
``PYTHONPATH`` (core tests, no install) falls back to the package folder next to its module.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from pathlib import Path


def share_path(package: str, relative: str,
               usable: Callable[[Path], bool] = Path.exists) -> Path:
    """``share/<package>/<relative>`` of the install if ``usable`` (else the source tree's)."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
        try:
            installed = Path(get_package_share_directory(package)) / relative
            if usable(installed):
                return installed
        except PackageNotFoundError:
            pass
    except ImportError:
        pass
    module = importlib.import_module(package)
    return Path(module.__file__).resolve().parents[1] / relative
