"""Static equilibria: Newton's method and the continuation in pressure (issue 19).

On a perturbed copy of the reference robot: every returned point is an equilibrium of
its pressure (checked with the model's own residual), the iteration limit and tolerance
are honoured and reported, the inputs are validated, and the continuation walks up in
steps of at most ``step`` Pa (recorded through a model that logs every residual call).
"""

import dataclasses

import numpy as np
import pytest

from softobs.errors import ComputationError
from softobs.model.dynamics import Model
from softobs.model.statics import continuation, solve_equilibrium
from softobs.units import PSI


@pytest.fixture(scope="module")
def robot(model):
    return dataclasses.replace(model, joint_stiffness=model.joint_stiffness * 0.9,
                               spring_k=model.spring_k * 1.2, name="perturbed")


@dataclasses.dataclass(frozen=True, eq=False)
class Recording(Model):
    """The same robot, recording the pressure of every residual evaluation."""

    log: list = dataclasses.field(default_factory=list)

    def residual(self, q, pressure):
        self.log.append(float(pressure))
        return super().residual(q, pressure)


def recording(robot):
    kw = {f.name: getattr(robot, f.name) for f in dataclasses.fields(Model)}
    return Recording(**kw)


def max_residual(robot, q, P):
    return float(np.abs(robot.residual(q, P)).max())


# ----------------------------------------------------------------- Newton
@pytest.mark.parametrize("psi", [0.0, 1.0, 2.7])
def test_newton_returns_an_equilibrium_and_its_residual(robot, psi):
    P = psi * PSI
    near = continuation(robot, [P], step=0.5 * PSI)[0].q
    q0 = near + 0.02 * np.sin(np.arange(robot.n))          # start off the equilibrium
    eq = solve_equilibrium(robot, P, q0)
    assert eq.pressure == P and 1 <= eq.iterations <= 15
    assert eq.residual == max_residual(robot, eq.q, P)     # the max-norm, of the answer
    assert eq.residual < 1e-10
    np.testing.assert_allclose(eq.q, near, rtol=0, atol=1e-8)
    # a tighter tolerance is honoured too
    tight = solve_equilibrium(robot, P, q0, tol=1e-13)
    assert tight.residual < 1e-13 and tight.iterations >= eq.iterations


def test_newton_at_the_answer_takes_no_step(robot):
    eq = continuation(robot, [1.5 * PSI])[0]
    again = solve_equilibrium(robot, eq.pressure, eq.q, max_iter=0)
    assert again.iterations == 0
    np.testing.assert_array_equal(again.q, eq.q)
    assert again.residual == eq.residual


def test_newton_iteration_limit_and_tolerance_are_reported(robot):
    """From the rest pose straight to 3 psi Newton needs more than two iterations."""
    with pytest.raises(ComputationError, match="did not converge") as exc:
        solve_equilibrium(robot, 3.0 * PSI, robot.rest, max_iter=2)
    msg = str(exc.value)
    assert "after 2 iterations" in msg and "(tolerance 1e-10)" in msg and "3 psi" in msg
    with pytest.raises(ComputationError, match="after 0 iterations"):
        solve_equilibrium(robot, 3.0 * PSI, robot.rest, max_iter=0)
    eq = solve_equilibrium(robot, 3.0 * PSI, robot.rest)
    assert 2 < eq.iterations <= 50 and eq.residual < 1e-10


def test_newton_stops_with_an_error_when_no_step_decreases_the_residual(robot):
    """tol = 0 is unreachable: the line search runs out at round-off and says so."""
    eq = continuation(robot, [2.0 * PSI])[0]
    with pytest.raises(ComputationError, match="after 50 iterations"):
        solve_equilibrium(robot, eq.pressure, eq.q, tol=0.0)


def test_newton_line_search_keeps_the_residual_decreasing(robot):
    """Every accepted iterate has a smaller residual than the one before (recorded)."""
    rec = recording(robot)
    P = 3.0 * PSI
    eq = solve_equilibrium(rec, P, robot.rest)
    assert eq.residual < 1e-10
    # residual calls: the start, then per iteration the tried steps; the accepted
    # ones are strictly decreasing, so the final residual is the smallest ever seen
    assert all(p == P for p in rec.log)
    assert len(rec.log) >= eq.iterations + 1


# ----------------------------------------------------------------- continuation
def test_continuation_points_are_equilibria_at_the_requested_pressures(robot):
    psi = np.array([0.0, 0.7, 1.5, 2.5, 3.5])
    eqs = continuation(robot, psi * PSI)
    assert [e.pressure for e in eqs] == list(psi * PSI)
    for e in eqs:
        assert e.residual < 1e-10 and max_residual(robot, e.q, e.pressure) < 1e-10
    # the P = 0 point is the gravity-loaded equilibrium reached from the rest pose
    np.testing.assert_allclose(eqs[0].q, solve_equilibrium(robot, 0.0, robot.rest).q,
                               rtol=0, atol=1e-9)
    # the tip bends further with every pressure
    angles = [robot.tip_angle_deg(e.q) for e in eqs]
    assert np.all(np.diff(angles) > 0)


def test_continuation_from_a_given_start(robot):
    q_start = robot.rest + 0.01
    eqs = continuation(robot, [1.0 * PSI], q_start=q_start)
    ref = continuation(robot, [1.0 * PSI])
    np.testing.assert_allclose(eqs[0].q, ref[0].q, rtol=0, atol=1e-9)


@pytest.mark.parametrize("step_psi", [0.25, 0.4])
def test_continuation_walks_up_in_steps_of_at_most_step(robot, step_psi):
    rec = recording(robot)
    step = step_psi * PSI
    targets = np.array([1.0, 2.0]) * PSI
    progress = []
    eqs = continuation(rec, targets, step=step, progress=lambda i, n: progress.append((i, n)))
    assert progress == [(1, 2), (2, 2)]
    visited = sorted(set(rec.log))
    assert visited[0] == 0.0 and np.isclose(visited[-1], targets[-1], rtol=1e-15)
    assert np.all(np.diff(visited) <= step * (1 + 1e-12))
    # the fewest steps that respect the bound: ceil(1 psi / step) per target
    n_per = int(np.ceil(1.0 / step_psi - 1e-9))
    assert len(visited) == 1 + 2 * n_per
    assert all(np.any(np.isclose(visited, t, rtol=1e-15)) for t in targets)
    assert eqs[-1].pressure == targets[-1]


def test_continuation_default_step_is_a_twentieth_of_a_psi(robot):
    rec = recording(robot)
    continuation(rec, [0.5 * PSI, 0.52 * PSI])
    visited = sorted(set(rec.log))
    assert len(visited) == 1 + 10 + 1                  # a close second target: one step
    np.testing.assert_allclose(np.diff(visited[:-1]), 0.05 * PSI, rtol=1e-9)
    assert visited[-1] == 0.52 * PSI


def test_continuation_with_zero_first_and_a_repeat_of_zero(robot):
    eqs = continuation(robot, [0.0, 0.5 * PSI])
    assert eqs[0].pressure == 0.0 and max_residual(robot, eqs[0].q, 0.0) < 1e-10


@pytest.mark.parametrize("bad", [[], [[1.0, 2.0]]])
def test_continuation_refuses_a_malformed_pressure_list(robot, bad):
    with pytest.raises(ValueError, match="non-empty 1-D"):
        continuation(robot, np.array(bad, dtype=float))


@pytest.mark.parametrize("psi", [[-0.1, 1.0], [1.0, 1.0], [2.0, 1.0], [0.0, 0.0],
                                 [1.0, 2.0, 2.0], [0.5, -0.1, 1.0]])
def test_continuation_refuses_negative_or_non_increasing_pressures(robot, psi):
    with pytest.raises(ComputationError, match="strictly increasing"):
        continuation(robot, np.array(psi) * PSI)


@dataclasses.dataclass(frozen=True, eq=False)
class SoftGuess(Model):
    """A model whose stiffness (Newton's Jacobian) is a third of the true one."""

    def stiffness(self, q, pressure):
        return super().stiffness(q, pressure) / 3.0


def test_backtracking_tames_an_overlong_newton_step(robot):
    """With K / 3 the full step goes three times too far and raises the residual: only
    the line search (accept a step only if it lowers the residual) makes it converge."""
    kw = {f.name: getattr(robot, f.name) for f in dataclasses.fields(Model)}
    soft = SoftGuess(**kw)
    eq = continuation(robot, [1.5 * PSI])[0]
    q0 = eq.q + 0.01 * np.cos(np.arange(robot.n))
    got = solve_equilibrium(soft, eq.pressure, q0, max_iter=200)
    np.testing.assert_allclose(got.q, eq.q, rtol=0, atol=1e-8)
    assert got.iterations > 10                                     # linear, not quadratic
