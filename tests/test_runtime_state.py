"""The controller under hostile use at run time: threads, edits between steps, any Python value.

Each test here is a regression test of a way the exact-or-nothing promise was broken
(docs/reliability.md, "Runtime state and input"): concurrent steps mixing their buffers,
non-finite or contradictory limits, bounds and weights accepted, in-place edits of limits
that the fast path never saw, and exceptions out of ``step`` for values such as ``10**400``.
"""

from __future__ import annotations

import math
import sys
import threading
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import pytest
from shipped import fresh_robot, task

import ccmc
from ccmc import Controller, Robot
from ccmc.terms.bound import Bound, constant_bound

PATHS: dict[str, dict[str, Any]] = {
    "default": {},
    "numpy": {"compiled_loops": False},
    "cvxpy": {"backend": "cvxpy"},
    "daqp": {"backend": "daqp"},
    "daqp-numpy": {"backend": "daqp", "compiled_loops": False},
}
"""Every path and backend a step can take: the default backend with and without the compiled
loops, the cvxpy reference, daqp with and without them."""


def fresh(name: str = "plrcm") -> Robot:
    """A robot of its own: these tests change limits."""
    return fresh_robot(name)


def translate_gaze(robot: Robot, **options: Any) -> Controller:
    if options.get("backend") == "daqp":
        pytest.importorskip("daqp", reason="backend 'daqp' needs the daqp package (the test extra)")
    return Controller(robot, task("translate-gaze"), **options)


@contextmanager
def fine_thread_switches() -> Iterator[None]:
    """Switch threads as often as the interpreter can, so that steps interleave mid-step."""
    before = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)
    try:
        yield
    finally:
        sys.setswitchinterval(before)


def in_threads(*jobs: Callable[[], None]) -> None:
    """Run the jobs in threads at once; re-raise the first failure after all have ended."""
    failures: list[BaseException] = []

    def guarded(job: Callable[[], None]) -> None:
        try:
            job()
        except BaseException as exc:
            failures.append(exc)

    with fine_thread_switches():
        threads = [threading.Thread(target=guarded, args=(job,)) for job in jobs]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    if failures:
        raise failures[0]


def stepper(
    controller: Controller,
    q: np.ndarray,
    command: list[float],
    steps: int,
    check: Callable[[np.ndarray], None],
    same: bool = True,
) -> Callable[[], None]:
    """A job: step from the same q with the same command, checking q + dq of every moving
    step and (``same``) that every step gives the dq this input gives when stepped alone."""
    alone = controller.step(q, command).dq if same else None

    def job() -> None:
        for _ in range(steps):
            result = controller.step(q, command)
            if result.moved:
                check(q + result.dq)
            else:
                assert np.all(result.dq == 0.0)
            if alone is not None:
                np.testing.assert_allclose(result.dq, alone, rtol=0, atol=1e-9)

    return job


def within(robot: Robot) -> Callable[[np.ndarray], None]:
    def check(after: np.ndarray) -> None:
        lo, hi = robot.lower, robot.upper
        assert np.all(after >= lo) and np.all(after <= hi), f"q + dq = {after} outside [{lo}, {hi}]"

    return check


# -- 1. threads ------------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("path", list(PATHS))
def test_concurrent_steps_on_one_controller_never_break_a_limit(path: str) -> None:
    """One thread just below d1's upper limit (100 mm) with a small command, one from q = 0
    with a large one: the near-limit thread must never get the other's 20 mm of d1."""
    robot = fresh()
    c = translate_gaze(robot, **PATHS[path])
    near = np.zeros(8)
    near[0] = 99.9
    alone = c.step(near, [-0.05, 0, 0, 0, 0, 0])
    assert alone.ok and 0 < alone.dq[0] <= 0.1, "the near-limit step must move d1 a little"
    far = c.step(np.zeros(8), [-50.0, 0, 0, 0, 0, 0])
    assert far.ok and far.dq[0] > 10, "the large step must move d1 a lot"
    check = within(robot)
    in_threads(
        stepper(c, near, [-0.05, 0, 0, 0, 0, 0], 300, check),
        stepper(c, np.zeros(8), [-50.0, 0, 0, 0, 0, 0], 300, check),
        stepper(c, near, [-0.05, 0, 0, 0, 0, 0], 300, check),
    )


def test_concurrent_steps_on_the_cvxpy_backend() -> None:
    robot = fresh()
    c = translate_gaze(robot, backend="cvxpy")
    near = np.zeros(8)
    near[0] = 99.9
    check = within(robot)
    in_threads(
        stepper(c, near, [-0.05, 0, 0, 0, 0, 0], 15, check),
        stepper(c, np.zeros(8), [-50.0, 0, 0, 0, 0, 0], 15, check),
    )


@pytest.mark.slow
@pytest.mark.parametrize("path", ["default", "cvxpy", "daqp"])
def test_separate_controllers_of_one_robot_in_threads(path: str) -> None:
    """Controllers share the robot, not its kinematics buffers (nor Robot.fk's)."""
    robot = fresh()
    a, b = translate_gaze(robot, **PATHS[path]), translate_gaze(robot, **PATHS[path])
    near = np.zeros(8)
    near[0] = 99.9
    expected = robot.fk(near, "gaze")

    def kinematics() -> None:
        for _ in range(300):
            assert np.array_equal(robot.fk(near, "gaze"), expected)
            robot.jacobian(np.zeros(8), "tool")

    check = within(robot)
    in_threads(
        stepper(a, near, [-0.05, 0, 0, 0, 0, 0], 300, check),
        stepper(b, np.zeros(8), [-50.0, 0, 0, 0, 0, 0], 300, check),
        kinematics,
    )


@pytest.mark.slow
@pytest.mark.parametrize("path", ["default", "cvxpy", "daqp"])
def test_limits_changed_by_another_thread_are_never_mixed(path: str) -> None:
    """While one thread switches d1's limits between two sets, every moving step of the
    others meets one of the sets whole (a step takes the limits of its start, never half)."""
    robot = fresh()
    c = translate_gaze(robot, **PATHS[path])
    loose = (robot.lower, robot.upper)
    lo, hi = robot.lower.copy(), robot.upper.copy()
    hi[0], lo[1] = 0.5, -0.5  # d1 at most 0.5 mm, d2 at least -0.5 mm
    tight = (lo, hi)
    sets = (loose, tight)
    stop = threading.Event()

    def switcher() -> None:
        i = 0
        while not stop.is_set():
            robot.set_limits(*sets[i % 2])
            i += 1

    def check(after: np.ndarray) -> None:
        assert any(np.all(after >= s[0]) and np.all(after <= s[1]) for s in sets), f"q + dq = {after}"

    def steps() -> None:
        try:
            stepper(c, np.zeros(8), [-5.0, 0, 0, 0, 0, 0], 200, check, same=False)()
            stepper(c, np.zeros(8), [0, -5.0, 0, 0, 0, 0], 200, check, same=False)()
        finally:
            stop.set()

    in_threads(switcher, steps)


# -- 2. non-finite, contradictory and out-of-range values ------------------------------------


def test_limits_are_checked_when_set_and_refused_ones_change_nothing() -> None:
    robot = fresh()
    lo, hi = robot.limits
    bad: list[tuple[dict[str, Any], str]] = [
        ({"upper": np.r_[math.nan, hi[1:]]}, "upper must be finite numbers; not finite: d1"),
        ({"lower": np.r_[-math.inf, lo[1:]]}, "lower must be finite numbers; not finite: d1"),
        ({"lower": hi + 1.0}, "lower limits must not be above upper ones; contradictory: d1 (101 > 100)"),
        ({"upper": [*hi.tolist()[:7], 10**400]}, "upper must be 8 numbers"),
        ({"upper": hi[:7]}, "upper must have 8 entries"),
        ({"upper": [str(x) for x in hi]}, "text"),
        ({"upper": hi.astype(complex)}, "complex"),
        ({"lower": lo > 0}, "booleans"),
    ]
    for change, message in bad:
        with pytest.raises(ccmc.InputError, match=message.replace("(", r"\(").replace(")", r"\)")):
            robot.set_limits(**change)
        assert robot.limits == (lo, hi)
        if len(change) == 1:  # the same through assignment
            (side, value) = next(iter(change.items()))
            with pytest.raises(ccmc.InputError):
                setattr(robot, side, value)
            assert robot.limits == (lo, hi)


@pytest.mark.parametrize("path", list(PATHS))
def test_non_finite_or_huge_weights_are_refused(path: str) -> None:
    c = translate_gaze(fresh(), **PATHS[path])
    before = c.compiled.objective("joints").weights
    for w in (1e300, math.nan, -1.0, 10**400, "X", "HHX", True, [1.0] * 3, np.full(8, 2e6), 1 + 1j):
        with pytest.raises(ccmc.InputError):
            c.set_weights("joints", w)
        assert np.array_equal(c.compiled.objective("joints").weights, before)
    with pytest.raises(ccmc.InputError):
        c.compiled.objective("joints").weights = np.full(8, math.nan)
    assert c.step(np.zeros(8), [1, 0, 0, 0, 0, 0]).ok  # and the controller still steps


@pytest.mark.parametrize("path", list(PATHS))
def test_non_finite_bounds_are_refused_and_the_old_bound_stays(path: str) -> None:
    c = translate_gaze(fresh(), **PATHS[path])
    term: Any = c.compiled.constraint("interval gaze #2")
    for value in (math.nan, math.inf, 10**400):
        with pytest.raises(ccmc.InputError):
            term.upper = constant_bound(np.full(3, value))
    with pytest.raises(ccmc.InputError, match="a Bound"):
        term.upper = "0.001"
    with pytest.raises(ccmc.InputError, match="3 entries"):
        term.upper = constant_bound(np.full(2, 0.1))
    with pytest.raises(ccmc.InputError, match="cannot be removed"):
        term.upper = None
    assert c.step(np.zeros(8), [1, 0, 0, 0, 0, 0]).ok


def test_a_bound_function_that_returns_nan_holds_the_robot() -> None:
    """A user's bound function is run each step: a NaN from it is 'invalid-input', no motion."""
    c = translate_gaze(fresh())
    term: Any = c.compiled.constraint("interval gaze #2")
    term.upper = lambda state: np.full(3, math.nan)
    result = c.step(np.zeros(8), [1, 0, 0, 0, 0, 0])
    assert result.status == "invalid-input" and "interval gaze #2" in result.message
    assert np.all(result.dq == 0.0)


def test_a_tightened_limit_is_used_on_every_path_at_the_next_step() -> None:
    for options in PATHS.values():
        robot = fresh()
        c = translate_gaze(robot, **options)
        assert c.step(np.zeros(8), [-5, 0, 0, 0, 0, 0]).dq[0] > 2.0
        robot.upper = np.r_[2.0, robot.upper[1:]]
        result = c.step(np.zeros(8), [-5, 0, 0, 0, 0, 0])
        assert result.status == "infeasible" or (result.moved and result.dq[0] <= 2.0), options


def test_huge_limits_do_not_change_the_answer() -> None:
    """A limit of 1e20 acts as one 1e6 mm away (ccmc.limits.UNBOUNDED): the same dq as 1e3."""
    for options in PATHS.values():
        answers = []
        for big in (1e3, 1e20):
            robot = fresh()
            robot.set_limits(np.r_[-big, robot.lower[1:]], np.r_[big, robot.upper[1:]])
            answers.append(translate_gaze(robot, **options).step(np.zeros(8), [-5, 0, 0, 0, 0, 0]))
        assert answers[0].ok and answers[1].ok, (options, answers[1].message)
        np.testing.assert_allclose(answers[1].dq, answers[0].dq, atol=1e-9, err_msg=str(options))


def test_port_and_settings_are_checked() -> None:
    robot = fresh("panda-laparoscope")
    c = Controller(robot, task("rcm-translate-gaze"))
    port: Any = next(t for t in c.compiled.constraints if hasattr(t, "set_port"))
    before = port.port
    for bad in ([math.nan, 0, 0], [0, 0], [10**400, 0, 0], "0,0,0", [1e12, 0, 0]):
        with pytest.raises(ccmc.InputError):
            port.set_port(bad)
        assert np.array_equal(port.port, before)
    for value in (-1.0, math.nan, 0.0, "1", 10**400):
        with pytest.raises(ccmc.InputError):
            c.deadline = value
    for value in (-1.0, math.nan, 2.0):
        with pytest.raises(ccmc.InputError):
            c.singular_tol = value
    c.deadline = 0.5
    assert c.deadline == 0.5


# -- 3. nothing a caller can reach changes behind the controller's back ----------------------


def test_arrays_a_caller_can_reach_are_read_only() -> None:
    robot = fresh()
    c = translate_gaze(robot)
    objective = c.compiled.objective("gaze")
    interval: Any = c.compiled.constraint("interval gaze #2")
    reachable = {
        "robot.lower": robot.lower,
        "robot.upper": robot.upper,
        "robot.home": robot.home,
        "robot.prismatic": robot.prismatic,
        "robot.passive": robot.passive,
        "robot.locked": robot.locked,
        "weights": objective.weights,
        "scale": objective.scale,
        "rows.dofs": objective.rows.dofs,
        "bound.constant": interval.upper.constant,
        "bound.factor": interval.upper.factor,
    }
    for name, array in reachable.items():
        with pytest.raises(ValueError, match="read-only"):
            array[0] = 1
        with pytest.raises(ValueError):
            array.setflags(write=True)  # views of read-only data, or frozen owners: cannot be opened
        assert not array.flags.writeable, name
    with pytest.raises(TypeError):
        robot.lock["d1"] = 0.0  # type: ignore[index]


def test_structure_cannot_be_reassigned() -> None:
    robot = fresh()
    c = translate_gaze(robot)
    for obj, name, value in (
        (robot, "n", 3),
        (robot, "chain", None),
        (robot, "joint_names", ("a",)),
        (c, "robot", fresh()),
        (c, "compiled", None),
        (c.compiled.objective("gaze"), "rows", None),
        (c.compiled.constraint("joint-limits"), "index", np.arange(2)),
        (interval_bound(c), "constant", np.zeros(3)),
    ):
        with pytest.raises(AttributeError, match="is fixed once built"):
            setattr(obj, name, value)


def interval_bound(c: Controller) -> Bound:
    term: Any = c.compiled.constraint("interval gaze #2")
    assert isinstance(term.upper, Bound)
    return term.upper


def test_an_assigned_limit_array_cannot_be_edited_in_place_afterwards() -> None:
    """The finding: ``robot.upper = arr`` then ``robot.upper[0] = 2``. The stored limits are
    a read-only copy, so neither that write nor a write into ``arr`` reaches the controller."""
    robot = fresh()
    c = translate_gaze(robot)
    arr = robot.upper.copy()
    robot.upper = arr
    with pytest.raises(ValueError, match="read-only"):
        robot.upper[0] = 2.0
    arr[0] = 0.5  # the caller's own array: not the robot's
    assert robot.upper[0] == 100.0
    assert c.step(np.zeros(8), [-5, 0, 0, 0, 0, 0]).dq[0] > 2.0


# -- 4. step() returns a result for every value ----------------------------------------------


class Hostile:
    """A container whose every protocol method raises."""

    def __len__(self) -> int:
        raise RuntimeError("no length")

    def __iter__(self) -> Any:
        raise RuntimeError("no iteration")

    def __array__(self, *args: Any, **kwargs: Any) -> Any:
        raise RuntimeError("no array")


def hostile_values(n: int) -> list[Any]:
    """Values for a vector of n numbers that must each be refused (``invalid-input``)."""
    zeros = [0] * (n - 1)
    return [
        [10**400, *zeros],
        [-(2**1024), *zeros],
        [1e10, *zeros],
        [1.7e308, *zeros],
        np.full(n, 1e300),
        np.zeros(n, dtype=complex) + 1j,
        [1 + 0j, *zeros],
        np.zeros(n, dtype=bool),
        [True, *zeros],
        ["1"] * n,
        [b"1", *zeros],
        "1" * n,
        b"\x00" * n,
        np.zeros(n, dtype="datetime64[s]"),
        np.zeros(n, dtype="timedelta64[s]"),
        np.zeros(n, dtype="U3"),
        np.zeros(1, dtype=[("a", float, n)]),
        np.array([1.0, *zeros[1:], None], dtype=object),
        np.array([1.0, *zeros[1:], "x"], dtype=object),
        [[1.0], *zeros],
        {"x": 1.0},
        set(range(n)),
        (x for x in range(n)),
        Hostile(),
        None,
        object(),
        np.longdouble("1e400") * np.ones(n, dtype=np.longdouble),
        [math.nan] * n,
        list(range(10**6)),
        np.zeros((1, n)),
        np.zeros(n - 1),
    ]


@pytest.mark.parametrize("path", ["default", "cvxpy", "daqp"])
def test_step_returns_a_result_for_every_value(path: str) -> None:
    c = translate_gaze(fresh(), **PATHS[path])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no RuntimeWarning or ComplexWarning reaches the caller
        results = [c.step(np.zeros(8), value) for value in hostile_values(6)]
        results += [c.step(value, [1, 0, 0, 0, 0, 0]) for value in hostile_values(8)]
    for result in results:
        assert result.status == "invalid-input", (result.status, result.message)
        assert np.all(result.dq == 0.0)
    assert c.step(np.zeros(8), [1, 0, 0, 0, 0, 0]).ok


def test_every_real_numpy_dtype_is_read_as_its_value() -> None:
    c = translate_gaze(fresh())
    q = np.zeros(8)
    reference = c.step(q, np.array([1.0, 0, 0, 0, 0, 0])).dq
    for dtype in (np.int8, np.int16, np.int32, np.int64, np.uint8, np.uint16, np.uint32, np.uint64,
                  np.float16, np.float32, np.float64, np.longdouble):  # fmt: skip
        command = np.array([1, 0, 0, 0, 0, 0], dtype=dtype)
        for given in (command, command.tolist(), np.array(command.tolist(), dtype=object)):
            result = c.step(q.astype(dtype) if dtype != np.uint8 else q, given)
            assert result.ok, (dtype, result.message)
            np.testing.assert_allclose(result.dq, reference, atol=1e-12)
    assert c.step([0] * 8, [1, 0, 0, 0, 0, 0]).ok  # Python ints
    assert c.step(q, (1, 0, 0, 0, 0, 0)).ok
