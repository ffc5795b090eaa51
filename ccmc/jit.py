"""numba's ``njit`` when numba is installed (``pip install 'ccmc[fast]'``), else a no-op.

The compiled loops (:mod:`ccmc.kernels`, :mod:`ccmc.kinematics.compiled`,
:mod:`ccmc.backends.kkt`) are plain Python under the no-op, and their callers take the numpy
forms when ``AVAILABLE`` is False.
"""

from __future__ import annotations

from typing import Any

try:
    from numba import njit
except ImportError:  # pragma: no cover - exercised where numba is not installed
    AVAILABLE = False

    def njit(*args: Any, **kwargs: Any) -> Any:  # type: ignore[no-redef]
        def wrap(fn: Any) -> Any:
            return fn

        return wrap
else:
    AVAILABLE = True

__all__ = ["AVAILABLE", "njit"]
