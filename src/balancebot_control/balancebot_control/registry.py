"""Controller registry: one name -> one factory, used by evaluate/compare/tune and the nodes.

Each entry is ``'module:function'``; the factory is called as ``factory(scenario, **options)`` and
returns a :class:`~balancebot_control.interfaces.Controller`. Imports are lazy so that a missing
optional piece fails only when that controller is asked for.
"""

from __future__ import annotations

import importlib
from typing import Any

from balancebot_control.interfaces import Controller, ControllerError

FACTORIES: dict[str, str] = {
    'lqr': 'balancebot_control.lqr:make_lqr_controller',
    'pid': 'balancebot_control.pid:make_pid_controller',
    'dflc': 'balancebot_control.learning:make_dflc_controller',
    'dflc-literal': 'balancebot_control.learning:make_dflc_literal_controller',
    'mjaya-dflc': 'balancebot_control.learning:make_mjaya_dflc_controller',
    't1fnn': 'balancebot_control.learning:make_t1fnn_controller',
    'fcmac': 'balancebot_control.learning:make_fcmac_controller',
}


def controller_names() -> list[str]:
    """All registered controller names."""
    return list(FACTORIES)


def make_controller(name: str, scenario: Any, **options: Any) -> Controller:
    """Build controller ``name`` for ``scenario`` (a balancebot_sim Scenario)."""
    try:
        target = FACTORIES[name]
    except KeyError:
        msg = f'unknown controller {name!r}; choose one of {", ".join(FACTORIES)}'
        raise ControllerError(msg) from None
    module_name, function_name = target.split(':')
    factory = getattr(importlib.import_module(module_name), function_name)
    return factory(scenario, **options)
