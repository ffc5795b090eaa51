"""Controller.margins: the smallest slack of each hard constraint at a dq, checked by hand."""

from __future__ import annotations

import numpy as np
import pytest
from shipped import robot, task

from ccmc import Controller, InputError


def test_joint_limit_margin_is_the_distance_to_the_nearest_limit() -> None:
    r = robot("plrcm")
    ctrl = Controller(r, task("translate-gaze"))
    q = np.zeros(r.n)
    cmd = [1.0, 0, 0, 0, 0, 0]
    dq = ctrl.step(q, cmd).dq
    lo, hi = r.limits
    by_hand = float(np.min(np.minimum(hi - (q + dq), (q + dq) - lo)))
    assert ctrl.margins(q, cmd, dq)["joint-limits"] == pytest.approx(by_hand, abs=1e-12)


def test_a_margin_is_negative_exactly_where_a_violation_is_reported() -> None:
    r = robot("plrcm")
    ctrl = Controller(r, task("translate-gaze"))
    q = np.zeros(r.n)
    cmd = [1.0, 0, 0, 0, 0, 0]
    dq = ctrl.step(q, cmd).dq
    assert min(ctrl.margins(q, cmd, dq).values()) > -1e-9  # an executed step: every bound met
    bigger = 3 * dq
    found = {v.row.split(" ")[0] for v in ctrl.violations(q, cmd, bigger)}
    margins = ctrl.margins(q, cmd, bigger)
    assert found, "3 dq should break the gaze interval"
    assert all(m < -1e-6 for name, m in margins.items() if name.split(" ")[0] in found)


def test_the_rcm_cone_margin_is_the_linearized_bound_minus_the_predicted_offset() -> None:
    r = robot("passive-wrist")
    t = task("rcm-translate-gaze")
    ctrl = Controller(r, t)
    q = np.zeros(r.n)
    cmd = [1.0, 0, 0, 0, 0, 0]
    dq = ctrl.step(q, cmd).dq
    port = next(term for term in ctrl.compiled.constraints if term.name == "port")
    predicted = float(np.linalg.norm(port.rows.offset_after(dq)))  # type: ignore[attr-defined]
    bound = port.eps_linear  # type: ignore[attr-defined]  # eps - margin: what the step is checked against
    assert bound < 0.5
    assert ctrl.margins(q, cmd, dq)["port"] == pytest.approx(bound - predicted, abs=1e-9)


def test_margins_refuses_a_dq_of_the_wrong_length() -> None:
    r = robot("plrcm")
    ctrl = Controller(r, task("translate-gaze"))
    with pytest.raises(InputError, match="dq"):
        ctrl.margins(np.zeros(r.n), [1.0, 0, 0, 0, 0, 0], [0.0] * (r.n + 1))
