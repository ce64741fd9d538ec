"""The solvers from Python: the CLI's final errors on the public graphs, GTSAM-shaped iSAM2."""

import math

import numpy as np
import pytest

import touchtrack as tt
from conftest import REPO

GRAPHS = REPO / "crates" / "graph" / "tests" / "data"


@pytest.mark.parametrize("name,method", [
    ("intel", "lm"), ("intel", "gn"), ("intel", "isam2"), ("MIT", "lm"), ("MIT", "isam2"),
    ("manhattan", "lm"), ("CSAIL", "lm"), ("city10000", "lm"),
])
def test_solve_g2o_gives_the_command_lines_final_error(cli, name, method):
    path = GRAPHS / f"{name}.g2o"
    rust = cli("solve", path, "--method", method, "--json", json_out=True)
    py = tt.solve_g2o(path, method=method)
    assert py["final_error"] == pytest.approx(rust["final_error"], rel=1e-12, abs=1e-12)
    assert py["poses"].shape == (rust["poses"], 4)


def test_isam2_over_priors_and_betweens_matches_the_batch_solution():
    isam = tt.ISAM2(relinearize_threshold=0.01, relinearize_skip=1)
    sig = (0.1, 0.1, 0.05)
    odometry = (1.0, 0.0, math.pi / 2)
    for k in range(8):
        graph, values = tt.NonlinearFactorGraph(), tt.Values()
        if k == 0:
            graph.add_prior(tt.symbol("x", 0), (0.0, 0.0, 0.0), (1e-3, 1e-3, 1e-3))
            values.insert(tt.symbol("x", 0), (0.0, 0.0, 0.0))
        else:
            graph.add_between(tt.symbol("x", k - 1), tt.symbol("x", k), odometry, sig)
            values.insert(tt.symbol("x", k), (0.1 * k, 0.05, 0.0))
        if k == 4:  # loop closure back to the start of the square
            graph.add_between(tt.symbol("x", 4), tt.symbol("x", 0), (0.0, 0.0, 0.0), sig)
        isam.update(graph, values)
    est = isam.calculate_estimate()
    assert len(est) == 8 and tt.symbol("x", 7) in est
    x4 = est.at(tt.symbol("x", 4))
    assert abs(x4[0]) < 1e-6 and abs(x4[1]) < 1e-6
    assert isam.estimate()[tt.symbol("x", 2)] == pytest.approx((1.0, 1.0, math.pi), abs=1e-6)
    assert est.to_array().shape == (8, 4)
    assert isam.error() < 1e-9


def test_solver_errors_are_exceptions():
    with pytest.raises(tt.TouchtrackError, match="missing.g2o"):
        tt.solve_g2o("missing.g2o")
    with pytest.raises(tt.TouchtrackError, match="method"):
        tt.solve_g2o(GRAPHS / "intel.g2o", method="cg")
    graph = tt.NonlinearFactorGraph()
    with pytest.raises(tt.TouchtrackError):
        graph.add_prior(0, (0.0, 0.0, 0.0), (0.0, 1.0, 1.0))
    with pytest.raises(tt.TouchtrackError, match="a letter"):
        tt.symbol("1", 0)
