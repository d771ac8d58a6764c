"""numba's compiled kernels, loaded on request: ``LIPM_MPC_NUMBA=1`` in the environment.

A :class:`Kernel` is a plain-Python function (its source, which numba
compiles) with a signature. By default nothing here imports numba: the
callers run their numpy path. With the variable set, :meth:`Kernel.load`
imports numba and compiles the function, or loads it from numba's on-disk
cache (``__pycache__`` next to the source; where that is not writable,
numba's user-wide cache; ``NUMBA_CACHE_DIR`` overrides both). That costs a
process's start what the kernel saves per tick: importing numba and loading
a cached kernel took 0.9 s here (3.7 s where Python's bytecode is not
cached); compiling, the first time on a machine or after the source
changed, 2.8 s (5.5 s). numba holds the GIL while it does so (loaded from a
background thread, it stalled a 100 Hz loop in the same process by up to
0.3 s), so a kernel is loaded in the caller's thread before the control
loop: by :func:`lipm_mpc_ros.ros.runtime.run` before a node spins, or where
its user is built. The kernels: the feet's sampling
(:mod:`~lipm_mpc_ros.feet_kernel`) and the nominal tick's plan
(:mod:`~lipm_mpc_ros.nominal_kernel`).
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from typing import Any

#: Environment variable: ``1`` (or true, yes, on) loads the compiled kernels; anything else keeps numpy.
ENVIRONMENT: str = "LIPM_MPC_NUMBA"


def wanted() -> bool:
    """Whether the environment asks for the compiled kernels (``LIPM_MPC_NUMBA=1``)."""
    return os.environ.get(ENVIRONMENT, "").strip().lower() in ("1", "true", "yes", "on")


class Kernel:
    """One function compiled by numba on request.

    Args:
        source: The function numba compiles (nopython, ``nogil``, cached on disk).
        signature: Its numba signature, built from the ``numba`` module once it is imported.
    """

    def __init__(self, source: Callable[..., Any], signature: Callable[[Any], Any]) -> None:
        self._source, self._signature = source, signature
        self._lock = threading.Lock()
        #: The compiled function, None until :meth:`load` succeeded.
        self.compiled: Callable[..., Any] | None = None
        #: What happened to it: ``not loaded``, ``compiled (loaded in ... s)`` or ``failed: <why>``.
        self.status: str = "not loaded"

    def load(self) -> Callable[..., Any] | None:
        """Import numba and compile the kernel (or load it from numba's cache) in this thread; None on failure
        (no numba, or it cannot compile here: the caller's numpy path stays, :attr:`status` says why).

        A second call returns the same kernel; a failure is not retried.
        """
        with self._lock:
            if self.compiled is not None or self.status.startswith("failed"):
                return self.compiled
            started = time.perf_counter()
            try:
                import numba

                kernel = numba.njit(self._signature(numba), cache=True, nogil=True)(self._source)
            except Exception as error:
                self.status = f"failed: {type(error).__name__}: {error}"
                return None
            self.compiled = kernel
            self.status = f"compiled (loaded in {time.perf_counter() - started:.2f} s)"
            return kernel
