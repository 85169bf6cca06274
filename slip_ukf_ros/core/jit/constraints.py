"""The slip bounds of core/constraints.py compiled (numba): the very same Python functions.

:func:`slip_ukf_ros.core.constraints.project_one` and its helpers are compiled here with their
module globals rebound to the compiled helpers, so the numpy reference and the compiled kernels
run one source (``math.erfc``/``math.exp`` from numba's libm may round differently in the last
bit). ``project_slip(x, P, lo, hi)`` works in place on one filter's state (7,) and covariance
(7×7), as ``core/jit/filters.update_into`` calls it after each update.
"""

from __future__ import annotations

import types

from slip_ukf_ros.core import constraints
from slip_ukf_ros.core.jit import njit

#: in dependency order: each is compiled with the ones before it in its globals
_CHAIN = ("continued_fraction", "mills", "truncated_second_moment", "project_one")
_globals = dict(vars(constraints))
for _name in _CHAIN:
    _f = getattr(constraints, _name)
    _globals[_name] = njit(types.FunctionType(_f.__code__, _globals, _name, _f.__defaults__, _f.__closure__))

project_slip = _globals["project_one"]
truncated_second_moment = _globals["truncated_second_moment"]
