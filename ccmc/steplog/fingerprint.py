"""The fingerprint of a step: SHA-256 of the problem data the solver saw."""

from __future__ import annotations

import hashlib

import numpy as np

from ccmc.controller import Controller


def fingerprint(controller: Controller) -> str:
    """SHA-256 of every Parameter value of the compiled problem, in ``problem.parameters()`` order
    (after :meth:`Controller.sync_terms`: the same on the fast and the per-term path).

    A step that holds before the data are updated (``invalid-input``, ``singular``) leaves the
    previous step's values, so its fingerprint is the previous step's.
    """
    controller.sync_terms()
    h = hashlib.sha256()
    for param in controller.compiled.problem.parameters():
        h.update(param.name().encode())
        value = param.value
        if value is None:
            h.update(b"\0unset")
            continue
        arr = np.ascontiguousarray(value, dtype="<f8")
        h.update(repr(arr.shape).encode())
        h.update(arr.tobytes())
    return h.hexdigest()
