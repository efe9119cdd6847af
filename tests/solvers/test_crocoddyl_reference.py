"""Our solvers against Crocoddyl 3.2.1 on the reaching problems of tests/data.

The reference files come from scripts/reference/reaching.py (Crocoddyl's DDP, FDDP and BoxFDDP
in their own virtual environment); the problems are rebuilt here from the stored definition.
"""

from __future__ import annotations

import numpy as np
import pytest

from ioc.solvers import FDDP, ILQR
from tests.solvers.reaching import reaching_problem

ROBOTS = ["ur5", "talos_arm", "panda"]


@pytest.mark.parametrize("Solver, reference", [(ILQR, "ddp"), (FDDP, "fddp")])
@pytest.mark.parametrize("name", ROBOTS)
def test_matches_crocoddyl_optimum_and_iterations(name, Solver, reference):
    problem, meta, arrays = reaching_problem(name)
    expected = meta["results"][reference]
    result = Solver(max_iter=200).solve(problem, us_init=arrays["us_init"])
    assert result.success, result.message
    assert result.cost == pytest.approx(expected["cost"], rel=1e-6)
    assert abs(result.iterations - expected["iterations"]) <= 0.1 * expected["iterations"]
    np.testing.assert_allclose(result.us, arrays[f"{reference}/us"], atol=1e-6)
    # The per-iteration path agrees too, not only the end point.
    costs = np.array([h.cost for h in result.history])
    n = min(len(costs), len(arrays[f"{reference}/costs"]))
    np.testing.assert_allclose(costs[:n], arrays[f"{reference}/costs"][:n], rtol=1e-6)


@pytest.mark.parametrize("name", ROBOTS)
def test_box_fddp_matches_crocoddyl_box_fddp(name):
    problem, meta, arrays = reaching_problem(name, bounded=True)
    expected = meta["results"]["boxfddp"]
    # 5e-5 is BoxFDDP's default stopping threshold (CROCODDYL_CONVENTIONS.md, section 2).
    result = FDDP(max_iter=200, tol=5e-5).solve(problem, us_init=arrays["us_init"])
    assert result.success, result.message
    assert result.cost == pytest.approx(expected["cost"], rel=1e-6)
    assert abs(result.iterations - expected["iterations"]) <= 0.1 * expected["iterations"]
    lower, upper = problem.u_bounds
    assert np.all(result.us >= lower) and np.all(result.us <= upper)
    active = np.isclose(result.us, lower) | np.isclose(result.us, upper)
    assert active.any()


@pytest.mark.parametrize(
    "name, noise, seed", [("ur5", 0.05, 7), ("panda", 0.05, 7), ("ur5", 1.0, 0)]
)
def test_fddp_from_perturbed_infeasible_trajectory_converges_and_closes_gaps(name, noise, seed):
    # A perturbation this large can also lead to another local optimum (seeds 2, 3, 5 do).
    problem, meta, arrays = reaching_problem(name)
    rng = np.random.default_rng(seed)
    xs_opt, us_opt = arrays["fddp/xs"], arrays["fddp/us"]
    xs_init = xs_opt + noise * rng.standard_normal(xs_opt.shape)  # a noisy "demonstration"
    us_init = us_opt + 10 * noise * rng.standard_normal(us_opt.shape)
    result = FDDP(max_iter=200).solve(problem, us_init=us_init, xs_init=xs_init)
    assert result.success, result.message
    step = problem.dynamics.step
    initial_gap = max(
        np.abs(step(x, u) - y).max()
        for x, u, y in zip(xs_init[:-1], us_init, xs_init[1:], strict=True)
    )
    assert initial_gap > 1e-2  # it really started infeasible
    assert np.abs(result.gaps).max() < 1e-10
    assert result.cost == pytest.approx(meta["results"]["fddp"]["cost"], rel=1e-6)
    if noise >= 1.0:  # large gaps: the first steps are partial and only shrink the gaps
        assert result.history[0].step < 1.0 and result.history[0].gap > 0.0
