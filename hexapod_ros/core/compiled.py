"""The compiled kernels (core.kernels) loaded when first used, not when a module that uses them is imported.

Importing numba and loading the kernels from its on-disk cache takes about half a second; a command or a node
that never runs a kernel (`hexapod --help`, `hexapod ik`, the recorder) should not pay it. A module that calls
kernels writes

    if TYPE_CHECKING:
        from hexapod_ros.core import kernels
    else:
        from hexapod_ros.core.compiled import kernels

and calls `kernels.fk_newton_one(...)` as before: the first attribute read imports core.kernels and copies its
names onto this object, so every later call is a plain attribute read (tens of nanoseconds). A node that runs a
kernel in its servo path loads it at start-up (`warm_up`), so the first setpoint pays no loading.
"""

from __future__ import annotations

from typing import Any


class _LazyKernels:
    """Stands for the module core.kernels until one of its names is read."""

    def __getattr__(self, name: str) -> Any:  # called only for a name not yet copied here
        if name.startswith("__"):  # copy, pickle and friends probing for dunders: the plain lookup's answer
            return object.__getattribute__(self, name)
        from hexapod_ros.core import kernels as module

        self.__dict__.update({k: v for k, v in vars(module).items() if not k.startswith("__")})
        return getattr(module, name)


kernels: Any = _LazyKernels()


def loaded() -> bool:
    """Whether the kernels' module has been imported (in this process)."""
    import sys

    return "hexapod_ros.core.kernels" in sys.modules


def warm_up(*names: str) -> None:
    """Load the named kernels (every one when none is named) from numba's cache now, compiling any that is
    not cached, so that their first call in a servo path is not a loading pause."""
    from hexapod_ros.core import kernels as module

    module.warm_up(*names)
