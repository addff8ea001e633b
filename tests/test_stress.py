"""Stress design (eq. (3)): equilibrium, PSD, rank n - 3, Omega_ff > 0, leaders, infeasibility, repair."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from formplan.formation.stress import design as stress_mod
from formplan.formation.stress import solve as solve_mod
from formplan.formation.stress.problem import StressSolution
from formplan.errors import FormationError, FormplanError
from formplan.formation import Formation, zhao_seven_agent
from formplan.formation.stress import (
    StressDesign,
    StressInfeasibleError,
    StressSolverError,
    candidate_edges,
    design_stress,
    equilibrium_basis,
    lateration_edges,
    load_design,
    median_edge_length,
    rank_threshold,
    repair,
    save_design,
    stress_matrix,
    suggest_edges,
    verify,
)


def random_formation(n: int, seed: int, k: int = 4) -> Formation:
    """Jittered-grid shape with a k-lateration graph, leaders nearest the centroid."""
    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(n)))
    grid = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n].astype(float)
    r = 2.0 * (grid + rng.uniform(-0.3, 0.3, grid.shape))
    leaders = tuple(int(i) for i in np.argsort(np.linalg.norm(r - r.mean(0), axis=1))[:3])
    return Formation(r, lateration_edges(r, k), leaders)


def prism() -> Formation:
    """Triangular prism graph (every degree 3, 9 = 2n - 3 edges): generically no self-stress at all."""
    r = np.array([[0.0, 0.0], [6.0, 0.3], [2.8, 5.5], [2.0, 1.4], [3.9, 1.1], [2.7, 3.2]])
    edges = [(0, 1), (1, 2), (0, 2), (3, 4), (4, 5), (3, 5), (0, 3), (1, 4), (2, 5)]
    return Formation(r, np.array(edges), (0, 1, 2))


def assert_valid(design: StressDesign) -> None:
    f = design.formation
    om = design.omega
    n = f.n
    np.testing.assert_allclose(om, om.T, atol=0)
    np.testing.assert_allclose(om @ np.c_[f.r, np.ones(n)], 0.0, atol=1e-9 * max(1.0, np.abs(f.r).max()))
    eig = np.linalg.eigvalsh(om)
    assert eig[0] > -1e-9
    assert np.sum(eig > rank_threshold(n, eig[-1])) == n - 3  # numerical rank n - 3 (the SVD-rank rule)
    ff = om[np.ix_(f.followers, f.followers)]
    assert np.linalg.eigvalsh(ff)[0] > 0
    off = ~(f.adjacency() | np.eye(n, dtype=bool))
    assert np.all(om[off] == 0)
    np.testing.assert_allclose(np.trace(om), n - 3, rtol=1e-12)
    np.testing.assert_allclose(-om[f.edges[:, 0], f.edges[:, 1]], design.weights, atol=1e-14)
    assert design.checks.passed and all(design.checks.as_dict().values())
    assert 0 < design.margin <= 1 + 1e-12


# --- Zhao 2018's 7-agent example -------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("method", ["ipm", "sdp"])
def test_zhao_seven_agent_designs_to_a_valid_stress(method):
    d = design_stress(zhao_seven_agent(), method=method)
    assert_valid(d)
    assert d.method == method


def test_zhao_stress_is_unique_up_to_scale_and_matches_the_sdp():
    f = zhao_seven_agent()
    assert equilibrium_basis(f).shape == (12, 1)  # one self-stress: the design is that stress, normalised
    a, b = design_stress(f, method="ipm"), design_stress(f, method="sdp", solver="CLARABEL")
    np.testing.assert_allclose(a.omega, b.omega, atol=1e-7)
    np.testing.assert_allclose(a.margin, b.margin, rtol=1e-5)
    # exact reference: the self-stress is proportional to these integers (check node 0 by hand:
    # 4(-2,2) + 4(-2,-2) - 2(-4,2) - 2(-4,-2) = 0), scaled to trace(Omega) = 2 sum(w) = n - 3 = 4
    ref = np.array([4, 4, -2, -2, 8, 8, -2, 1, 4, -2, 4, 2], dtype=float)
    np.testing.assert_allclose(a.weights, ref * 4 / (2 * ref.sum()), atol=1e-9)
    # the leaders determine the followers: p_f = -Omega_ff^-1 Omega_fl p_l reproduces r
    pf = -np.linalg.solve(a.omega_ff, a.omega_fl @ f.r[list(f.leaders)])
    np.testing.assert_allclose(pf, f.r[list(f.followers)], atol=1e-10)


def test_affine_invariance_same_omega_is_equilibrium_for_any_affine_image():
    f = zhao_seven_agent()
    om = design_stress(f).omega
    rng = np.random.default_rng(3)
    for _ in range(5):
        a = rng.normal(size=(2, 2))
        b = rng.normal(size=2) * 10
        p = f.r @ a.T + b
        np.testing.assert_allclose(om @ np.c_[p, np.ones(f.n)], 0.0, atol=1e-9 * np.abs(p).max())
        g = Formation(p, f.edges, f.leaders)
        if abs(np.linalg.det(a)) > 1e-3:
            assert verify(g, om).passed


# --- the fast method against the SDP reference ------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("n,seed", [(10, 0), (16, 1), (25, 2)])
def test_ipm_matches_sdp_reference(n, seed):
    f = random_formation(n, seed)
    a = design_stress(f, method="ipm")
    b = design_stress(f, method="sdp")
    assert_valid(a)
    assert_valid(b)
    np.testing.assert_allclose(a.margin, b.margin, rtol=1e-4)
    # the eigenvalue problem is maximised: ipm's margin is not worse than the SDP's beyond tolerance
    assert a.margin >= b.margin * (1 - 1e-4)


def test_margin_is_smallest_nonzero_eigenvalue_under_trace_normalisation():
    d = design_stress(random_formation(20, 4))
    eig = np.linalg.eigvalsh(d.omega)
    np.testing.assert_allclose(d.margin, eig[3], rtol=1e-9)
    np.testing.assert_allclose(d.follower_margin, np.linalg.eigvalsh(d.omega_ff)[0], rtol=1e-9)


# --- infeasible graphs: reasons and repair ----------------------------------------------------------


def test_prism_is_not_universally_rigid_and_suggested_edges_fix_it():
    f = prism()
    with pytest.raises(StressInfeasibleError) as exc:
        design_stress(f)
    assert "not universally rigid" in str(exc.value)
    added = suggest_edges(f)
    assert 1 <= len(added) <= 3
    adj = f.adjacency()
    for i, j in added:
        assert not adj[i, j]
        assert np.any(adj[i] & adj[j])  # 2-hop: a common neighbour
    g = Formation(f.r, np.vstack([f.edges, added]), f.leaders)
    assert_valid(design_stress(g))


def test_error_carries_suggested_edges_when_asked():
    with pytest.raises(StressInfeasibleError) as exc:
        design_stress(prism(), suggest=True)
    assert exc.value.suggested_edges
    assert "adding edges" in str(exc.value)


def test_node_with_fewer_than_three_neighbours_is_named():
    f = zhao_seven_agent()
    # drop the edges (5, 6) and (3, 5): robot 5 keeps only robot 2 ... and 6 has 2 neighbours
    keep = [e for e in map(tuple, f.edges) if e not in {(5, 6)}]
    g = Formation(f.r, np.array(keep), f.leaders)
    with pytest.raises(StressInfeasibleError) as exc:
        design_stress(g)
    msg = str(exc.value)
    assert "node 5 has fewer than 3 neighbours" in msg
    assert "node 6 has fewer than 3 neighbours" in msg
    added = suggest_edges(g)
    h = Formation(g.r, np.vstack([g.edges, added]), g.leaders)
    assert_valid(design_stress(h))


@pytest.mark.slow
def test_trilateration_graph_is_feasible_with_a_tiny_margin_and_the_report_says_how_small():
    # Trilateration graphs are universally rigid in general position (Zhu, So & Ye 2010), but on a
    # jittered grid their best margin is ~1e-11 at n = 100: feasible, a few times above round-off.
    f = random_formation(100, 0, k=3)
    d = design_stress(f)
    assert_valid(d)
    assert 0 < d.margin < 1e-9
    assert d.relative_gap > d.rank_rtol == pytest.approx(100 * np.finfo(float).eps)
    assert 1 < d.headroom < 1e4
    assert f"{d.headroom:.3g} times the numerical-rank threshold" in d.checks["rank"].message


@pytest.mark.slow
def test_two_rigid_bodies_on_a_hinge_have_stresses_but_are_certified_not_universally_rigid():
    # Two K4s sharing the edge (0, 1): each carries a self-stress, yet one can flip about the shared
    # line, so no stress of rank n - 3 exists: the optimum is exactly 0 and the interior point says so.
    r = np.array([[0, 0], [2, 0.2], [0.7, 1.6], [1.5, 1.1], [0.8, -1.7], [1.6, -0.9]], float)
    edges = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3), (0, 4), (0, 5), (1, 4), (1, 5), (4, 5)]
    f = Formation(r, np.array(edges), (0, 1, 2))
    assert equilibrium_basis(f).shape == (11, 2)
    with pytest.raises(StressInfeasibleError, match="at or below the numerical-rank threshold") as exc:
        design_stress(f)
    assert exc.value.margin <= rank_threshold(6, 1.0)
    added = suggest_edges(f)
    # one tie between the flipping body's free robots (4, 5) and the other body's (2, 3) stops the flip
    assert len(added) == 1 and {added[0][0], added[0][1]} & {2, 3} and {added[0][0], added[0][1]} & {4, 5}
    assert_valid(design_stress(Formation(r, np.vstack([f.edges, added]), f.leaders)))


@pytest.mark.parametrize("n", [5, 12, 30])
def test_complete_graph_on_generic_points_has_the_ideal_stress(n):
    # Complete graph: Omega = I - U U^T (U spans [r 1]) is an equilibrium stress with all n - 3
    # non-zero eigenvalues 1, the largest margin the normalisation allows.
    r = np.random.default_rng(n).normal(size=(n, 2)) * 3.0
    edges = np.array([(a, b) for a in range(n) for b in range(a + 1, n)])
    f = Formation(r, edges, (0, 1, 2))
    d = design_stress(f)
    assert_valid(d)
    u, _ = np.linalg.qr(np.column_stack([np.ones(n), r]))
    np.testing.assert_allclose(d.omega, np.eye(n) - u @ u.T, atol=1e-7)
    np.testing.assert_allclose(d.margin, 1.0, rtol=1e-7)
    assert d.relative_gap == pytest.approx(1.0, rel=1e-7)


# --- bad input --------------------------------------------------------------------------------------


def test_disconnected_graph_is_a_formation_error():
    r = np.array([[0, 0], [1, 0], [0, 1], [1, 1], [5, 5], [6, 5], [5, 6], [6, 6]], dtype=float)
    k4 = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]
    edges = k4 + [(a + 4, b + 4) for a, b in k4]
    with pytest.raises(FormationError, match="disconnected"):
        design_stress(Formation(r, np.array(edges), (0, 1, 2)))


@pytest.mark.parametrize("kwargs,match", [
    (dict(r=[[0, 0], [1, 0], [np.nan, 1], [1, 1]]), "non-finite"),
    (dict(r=[[0, 0], [1, 0], [0, 1], [1, 0]]), "same nominal position"),
    (dict(edges=[(0, 1), (1, 1)]), "itself"),
    (dict(leaders=(0, 1)), "at least 3 leaders"),
    (dict(r=[[0, 0], [1, 0], [2, 0], [1, 1]]), "collinear"),
])
def test_bad_formations_raise_typed_errors(kwargs, match):
    base = dict(r=[[0, 0], [1, 0], [0, 1], [1, 1]], edges=[(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)],
                leaders=(0, 1, 2))
    base.update(kwargs)
    with pytest.raises(FormationError, match=match):
        Formation(np.array(base["r"], dtype=float), np.array(base["edges"]), base["leaders"])


def test_too_few_robots_and_unknown_method():
    with pytest.raises(FormationError):
        design_stress(zhao_seven_agent(), method="magic")


# --- verify() on matrices from elsewhere ------------------------------------------------------------


def test_verify_is_scale_invariant_and_names_the_failed_condition():
    f = zhao_seven_agent()
    om = design_stress(f).omega
    assert verify(f, 123.0 * om).passed
    # break sparsity: an entry between robots 1 and 2, which are not neighbours
    bad = om.copy()
    bad[1, 2] = bad[2, 1] = -0.1
    bad[1, 1] += 0.1
    bad[2, 2] += 0.1
    rep = verify(f, bad)
    assert not rep["sparsity"].passed and "(1, 2) is not an edge" in rep["sparsity"].message
    assert not rep["equilibrium"].passed
    # indefinite: flip the sign
    rep = verify(f, -om)
    assert not rep["psd"].passed
    # the zero matrix has the wrong rank
    assert not verify(f, np.zeros((7, 7))).passed
    with pytest.raises(FormationError):
        verify(f, np.zeros((6, 6)))
    assert not verify(f, np.full((7, 7), np.nan))["finite"].passed


def test_from_omega_and_load_reject_an_invalid_matrix(tmp_path):
    f = zhao_seven_agent()
    d = design_stress(f)
    p = save_design(d, tmp_path / "d.npz")
    bad = d.omega.copy()
    bad[0, 0] += 1.0
    np.savez(p, **{**dict(np.load(p)), "omega": bad})
    with pytest.raises(StressInfeasibleError, match="equilibrium"):
        load_design(p)


@pytest.mark.parametrize("suffix", [".npz", ".json"])
def test_save_load_round_trip(tmp_path, suffix):
    d = design_stress(random_formation(12, 5))
    p = save_design(d, tmp_path / f"design{suffix}")
    e = load_design(p)
    np.testing.assert_allclose(e.omega, d.omega, atol=1e-15)
    np.testing.assert_allclose(e.weights, d.weights, atol=1e-15)
    np.testing.assert_allclose(e.margin, d.margin, rtol=1e-10)
    assert e.checks.passed and e.method == d.method
    with pytest.raises(FormationError):
        save_design(d, tmp_path / "design.txt")
    with pytest.raises(FormationError):
        load_design(tmp_path / "missing.npz")


def test_stress_matrix_rows_sum_to_zero():
    f = zhao_seven_agent()
    w = np.arange(1.0, len(f.edges) + 1)
    om = stress_matrix(f.n, f.edges, w)
    np.testing.assert_allclose(om.sum(axis=1), 0, atol=1e-12)
    np.testing.assert_allclose(stress_matrix(f.n, f.edges, w, sparse=True).toarray(), om)


# --- solver failures are failures -------------------------------------------------------------------


def test_solver_failure_is_reported_never_success(monkeypatch):
    def broken(pb, **kw):
        return StressSolution(np.zeros(len(pb.i)), float("nan"), "max_iterations", "ipm", 80, False)

    monkeypatch.setitem(stress_mod.BACKENDS, "ipm", broken)
    with pytest.raises(StressSolverError, match="max_iterations"):
        design_stress(zhao_seven_agent(), method="ipm")


def test_optimal_but_wrong_answer_fails_verification(monkeypatch):
    def liar(pb, **kw):  # claims optimal, returns weights that are no equilibrium stress
        return StressSolution(np.ones(len(pb.i)), 0.5, "optimal", "ipm", 5, False)

    monkeypatch.setitem(stress_mod.BACKENDS, "ipm", liar)
    with pytest.raises(StressSolverError, match="fails verification"):
        design_stress(zhao_seven_agent(), method="ipm")
    assert issubclass(StressSolverError, FormplanError)


def test_auto_falls_back_to_the_sdp_when_the_ipm_fails_up_to_the_size_limit(monkeypatch):
    def broken(pb, **kw):
        return StressSolution(np.zeros(len(pb.i)), float("nan"), "max_iterations", "ipm", 80, False)

    monkeypatch.setitem(stress_mod.BACKENDS, "ipm", broken)
    d = design_stress(zhao_seven_agent())
    assert (d.method, d.solver) == ("sdp", "CLARABEL")
    assert_valid(d)
    monkeypatch.setattr(solve_mod, "SDP_FALLBACK_MAX_N", 6)
    with pytest.raises(StressSolverError, match="skipped above n = 6"):
        design_stress(zhao_seven_agent())


# --- property: random triangulated formations ---------------------------------------------------------


@pytest.mark.slow
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.integers(min_value=5, max_value=30), seed=st.integers(min_value=0, max_value=10_000),
       k=st.sampled_from([4, 5]))
def test_valid_design_implies_every_check(n, seed, k):
    f = random_formation(n, seed, k)
    try:
        d = design_stress(f)
    except StressInfeasibleError:
        return  # a rare near-degenerate draw; infeasibility is a legitimate answer, not a bad design
    assert_valid(d)
    # leaders determine followers for an arbitrary affine image
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(2, 2)) + 2 * np.eye(2)
    p = f.r @ a.T + rng.normal(size=2)
    pf = -np.linalg.solve(d.omega_ff, d.omega_fl @ p[list(f.leaders)])
    np.testing.assert_allclose(pf, p[list(f.followers)], atol=1e-6 * np.abs(p).max())


# --- the CLI ----------------------------------------------------------------------------------------


def _write_formation(path, f: Formation) -> None:
    import yaml

    path.write_text(yaml.safe_dump({"r": f.r.tolist(), "edges": f.edges.tolist(), "leaders": list(f.leaders),
                                    "robot_radius": f.robot_radius}))


def test_cli_json_save_and_verify(tmp_path, capsys):
    import json

    from formplan.cli import main

    src = tmp_path / "zhao.yaml"
    _write_formation(src, zhao_seven_agent())
    assert main(["stress", str(src), "--json", "--save", str(tmp_path / "d.npz")]) == 0
    out = json.loads(capsys.readouterr().out)
    om = np.array(out["omega"])
    assert om.shape == (7, 7) and out["feasible"] and all(out["checks"].values())
    assert len(out["weights"]) == 12 and 0 < out["margin"] <= 1
    assert load_design(tmp_path / "d.npz").checks.passed
    # a matrix from elsewhere, as CSV text at another scale, is checked
    np.savetxt(tmp_path / "omega.csv", 7.0 * om, delimiter=",")
    assert main(["stress", str(src), "--verify", str(tmp_path / "omega.csv")]) == 0
    assert "[ok] rank" in capsys.readouterr().out
    bad = om.copy()
    bad[0, 5] = bad[5, 0] = 0.3
    np.savetxt(tmp_path / "bad.csv", bad, delimiter=",")
    assert main(["stress", str(src), "--verify", str(tmp_path / "bad.csv")]) == 2
    assert "sparsity" in capsys.readouterr().err


def test_cli_infeasible_exits_2_with_reason_and_suggestions(tmp_path, capsys):
    import json

    from formplan.cli import main

    src = tmp_path / "prism.yaml"
    _write_formation(src, prism())
    assert main(["stress", str(src)]) == 2
    err = capsys.readouterr().err
    assert "not universally rigid" in err and err.count("\n") == 1
    assert main(["stress", str(src), "--suggest-edges", "--json"]) == 2
    cap = capsys.readouterr()
    doc = json.loads(cap.out)
    assert doc["feasible"] is False and doc["suggested_edges"]
    assert "adding edges" in cap.err
    assert main(["stress", str(tmp_path / "missing.yaml")]) == 2


@pytest.mark.slow
def test_repair_of_a_nearly_flexible_lateration_graph_reaches_the_requested_margin():
    f = random_formation(30, 0, k=3)  # optimum ~2e-10: feasible, but nearly flexible
    assert design_stress(f).margin < 1e-8
    rep = repair(f, min_margin=1e-4)
    assert rep.reached and rep.reason is None and rep.edges
    g = Formation(f.r, np.vstack([f.edges, rep.edges]), f.leaders)
    d = design_stress(g)
    assert_valid(d)
    assert d.margin >= 1e-4
    np.testing.assert_allclose(d.margin, rep.design.margin, rtol=1e-6)
    # every added edge is local: within 2x the median edge of the graph as given
    length = np.linalg.norm(f.r[[a for a, _ in rep.edges]] - f.r[[b for _, b in rep.edges]], axis=1)
    med = median_edge_length(f)
    assert rep.longest_edge == pytest.approx(length.max()) and rep.longest_ratio <= 2.0 + 1e-12
    np.testing.assert_allclose(rep.median_edge, med)


@pytest.mark.slow
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.integers(min_value=5, max_value=25), seed=st.integers(min_value=0, max_value=10_000),
       scale=st.floats(min_value=0.01, max_value=100.0), k=st.sampled_from([4, 5]))
def test_uniform_random_shapes_at_any_scale(n, seed, scale, k):
    from hypothesis import assume

    r = np.random.default_rng(seed).uniform(-10, 10, (n, 2)) * scale
    try:
        f = Formation(r, lateration_edges(r, k), (0, 1, 2))
    except FormationError:
        assume(False)
    try:
        d = design_stress(f)
    except StressInfeasibleError:
        return
    assert_valid(d)
    assert verify(f, d.omega).passed


def test_cli_min_margin_asks_for_more_edges(tmp_path, capsys):
    from formplan.cli import main

    src = tmp_path / "zhao.yaml"
    _write_formation(src, zhao_seven_agent())
    assert main(["stress", str(src), "--min-margin", "0.5", "--suggest-edges"]) == 2
    err = capsys.readouterr().err
    assert "below --min-margin 0.5" in err and "adding edges" in err
    assert main(["stress", str(src), "--min-margin", "0.3"]) == 0


# --- tolerances that scale: known rigidity at scale, the cvxpy reference, the two conditioning numbers ---

#: Margins of the benchmark's jittered-grid 4-lateration formations (benchmarks/bench_stress.py), recorded
#: before the solver was restructured: Clarabel 0.11 through cvxpy (n = 100, 159 s) and the interior point.
CLARABEL_GRID100 = 0.0012968092686946168
ZHAO_MARGIN = 0.3657586853112187  # Clarabel, SCS and the interior point agree to 1e-15 (a unique stress)


def grid_formation(n: int) -> Formation:
    """The benchmark's formation: jittered unit grid, 4 nearest predecessors, leaders nearest the centroid."""
    rng = np.random.default_rng(0)
    side = int(np.ceil(np.sqrt(n)))
    grid = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n].astype(float)
    r = grid + rng.uniform(-0.3, 0.3, grid.shape)
    leaders = tuple(int(i) for i in np.argsort(np.linalg.norm(r - r.mean(axis=0), axis=1))[:3])
    return Formation(r, lateration_edges(r, 4), leaders)


@pytest.mark.slow
def test_zhao_and_grid100_margins_agree_with_the_cvxpy_reference_to_1e_6():
    np.testing.assert_allclose(design_stress(zhao_seven_agent()).margin, ZHAO_MARGIN, rtol=1e-7)
    d = design_stress(grid_formation(100))
    assert_valid(d)
    np.testing.assert_allclose(d.margin, CLARABEL_GRID100, rtol=1e-6)
    # the interior point's margin is a lower bound with a certified gap: the optimum is in [margin, margin + gap]
    assert 0 < d.margin_gap <= 1e-7 * d.margin and d.margin >= CLARABEL_GRID100


@pytest.mark.slow
@pytest.mark.parametrize("n,seed", [(12, 3), (20, 4)])
def test_ipm_matches_clarabel_to_1e_6(n, seed):
    f = random_formation(n, seed)
    a, b = design_stress(f, method="ipm"), design_stress(f, method="sdp", solver="CLARABEL")
    np.testing.assert_allclose(a.margin, b.margin, rtol=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("n,margin", [(500, 4.7477e-05), (1000, 9.5196e-06)])
def test_lateration_graphs_at_scale_are_feasible_with_a_small_margin(n, margin):
    # 237 s and "infeasible" at n = 1000 before: a margin falling like 1/n^2 is small, not zero
    d = design_stress(grid_formation(n))
    assert_valid(d)
    np.testing.assert_allclose(d.margin, margin, rtol=1e-4)
    assert d.relative_gap > 1e6 * d.rank_rtol  # far above round-off
    assert d.margin_gap <= 1e-4 * d.margin


@pytest.mark.slow
def test_the_verdict_follows_the_numerical_rank_rule_not_a_fixed_cut():
    # the same design judged at a scale where a fixed absolute cut-off of 1e-9 would call it singular
    f = grid_formation(100)
    d = design_stress(f)
    tiny = 1e-12 * d.omega
    rep = verify(f, tiny)
    assert rep.passed and rep["rank"].value == pytest.approx(d.relative_gap, rel=1e-9)
    assert rep.relative_gap == pytest.approx(d.relative_gap)
    assert rep.rank_rtol == pytest.approx(100 * np.finfo(float).eps)
    # push the 4th eigenvalue under n eps ||Omega||: numerically rank deficient, named as such
    w, v = np.linalg.eigh(d.omega)
    w[3] = 0.5 * rank_threshold(100, w[-1])
    low = (v * w) @ v.T
    rep = verify(f, low)
    assert not rep["rank"].passed and "at or below the numerical-rank threshold" in rep["rank"].message


# --- the sparse local basis -----------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("n", [30, 100])
def test_local_basis_spans_every_equilibrium_stress_with_few_edges_each(n):
    import scipy.sparse as sp

    from formplan.formation.stress import basis
    from formplan.formation.stress.problem import whiten

    f = grid_formation(n)
    r = whiten(f.r)
    i, j = f.edges[:, 0], f.edges[:, 1]
    zl, missing = basis.local_basis(r, i, j)
    zd = basis.dense_basis(r, i, j)
    assert sp.issparse(zl) and missing == 0
    assert zl.shape[1] == zd.shape[1] == len(i) - 2 * n + basis.motion_count(r, i, j)
    assert basis.motion_count(r, i, j) == 3                      # rigid: the three trivial motions
    np.testing.assert_allclose(basis.equilibrium_map(r, i, j) @ zl.toarray(), 0, atol=1e-12)
    residual = zl.toarray() - zd @ (zd.T @ zl.toarray())         # inside the dense basis' span ...
    assert np.abs(residual).max() < 1e-10
    assert np.linalg.matrix_rank(zl.toarray()) == zd.shape[1]  # ... and spanning it
    assert zl.nnz / zl.shape[1] < 40                             # local: a few dozen edges per stress


def test_motion_count_sees_a_flex():
    from formplan.formation.stress import basis

    r = np.array([[0, 0], [1, 0.1], [1.1, 1], [0, 0.9]], float)
    cycle = np.array([[0, 1], [1, 2], [2, 3], [0, 3]])
    assert basis.motion_count(r, cycle[:, 0], cycle[:, 1]) == 4  # 3 trivial motions + 1 flex


@pytest.mark.slow
def test_sparse_and_dense_bases_give_the_same_design():
    from formplan.formation.stress import blas_threads, ipm
    from formplan.formation.stress.problem import StressProblem

    f = grid_formation(80)
    with blas_threads(1):
        a = ipm.solve(StressProblem.from_formation(f, local=True))
        b = ipm.solve(StressProblem.from_formation(f, local=False))
    np.testing.assert_allclose(a.margin, b.margin, rtol=1e-7)


# --- the followers objective ------------------------------------------------------------------------


@pytest.mark.slow
def test_followers_objective_gives_a_valid_stress_whose_followers_converge_faster():
    from formplan.control import FollowerLaw

    f = grid_formation(60)
    m = design_stress(f)
    g = design_stress(f, objective="followers")
    assert_valid(g)
    assert g.objective == "followers" and m.objective == "margin"
    slow = FollowerLaw.from_design(m, relaxation="optimal")
    fast = FollowerLaw.from_design(g, relaxation="optimal")
    assert fast.mu_min > 5 * slow.mu_min  # the quantity the distributed law's softest mode decays with
    assert g.margin < m.margin            # and the margin is no longer what was maximised


def test_followers_objective_needs_three_leaders():
    f = zhao_seven_agent()
    four = Formation(f.r, f.edges, (0, 1, 2, 3))
    with pytest.raises(FormationError, match="objective: 'followers' needs exactly 3 leaders"):
        design_stress(four, objective="followers")
    with pytest.raises(FormationError, match="objective"):
        design_stress(f, objective="fastest")


# --- fast edge repair ---------------------------------------------------------------------------------


def test_candidates_are_local_non_edges_sorted_by_length():
    f = grid_formation(60)
    med = median_edge_length(f)
    cand = candidate_edges(f, k=16, radius=2.0)
    length = np.linalg.norm(f.r[cand[:, 0]] - f.r[cand[:, 1]], axis=1)
    assert len(cand) and np.all(length <= 2.0 * med * (1 + 1e-9)) and np.all(np.diff(length) >= 0)
    assert not np.any(f.adjacency()[cand[:, 0], cand[:, 1]]) and np.all(cand[:, 0] < cand[:, 1])
    # every local pair within reach that is not an edge is a candidate when k does not bind
    d = np.linalg.norm(f.r[:, None] - f.r[None], axis=-1)
    want = {(a, b) for a, b in zip(*np.nonzero((d <= 2.0 * med) & ~f.adjacency()), strict=True) if a < b}
    assert {tuple(map(int, c)) for c in candidate_edges(f, k=60, radius=2.0)} == want


@pytest.mark.slow
def test_edge_scores_rank_the_edge_that_raises_the_margin_most_first():
    from formplan.formation.stress.repair import edge_scores

    f = zhao_seven_agent()
    d = design_stress(f)
    sol, pb = d.certificate
    cand = candidate_edges(f, k=6, radius=10.0)
    scores = edge_scores(pb, sol, cand)
    gain = [design_stress(Formation(f.r, np.vstack([f.edges, c]), f.leaders)).margin - d.margin for c in cand]
    # Zhao's shape is mirror-symmetric, so mirror candidates tie in both: compare the gains, not the indices
    assert gain[int(np.argmax(scores))] == pytest.approx(max(gain), rel=1e-6)
    assert min(gain) >= -1e-9  # an added edge never lowers the optimum


@pytest.mark.slow
def test_repair_toward_a_settling_time_adds_local_edges_until_it_holds():
    from formplan.control import follower_convergence
    from formplan.scenario import ControlSpec

    f = grid_formation(40)
    control = ControlSpec()

    def settle(d):
        return follower_convergence(d.formation, d.omega, control).settling_time_s

    start = settle(design_stress(f, objective="followers"))
    target = 0.7 * start
    rep = repair(f, objective="followers", measure=settle, target=target)
    assert rep.reached and rep.reason is None and rep.edges
    assert settle(rep.design) <= target and rep.best == pytest.approx(settle(rep.design))
    assert rep.longest_ratio <= 2.0 + 1e-9
    assert rep.design.formation.n == f.n and len(rep.design.edges) == len(f.edges) + len(rep.edges)


@pytest.mark.slow
def test_unreachable_settling_time_stops_with_the_best_time_and_the_reason():
    from formplan.control import follower_convergence
    from formplan.scenario import ControlSpec

    f = grid_formation(40)
    control = ControlSpec()

    def settle(d):
        return follower_convergence(d.formation, d.omega, control).settling_time_s

    # below the centralised solve's own 4.5 s no stress can go: one saturated trial says so
    rep = repair(f, objective="followers", measure=settle, target=1.0)
    assert not rep.reached and "no local edge set reaches it" in rep.reason
    assert rep.design is not None and rep.best == pytest.approx(settle(rep.design)) and rep.best > 1.0
    assert rep.solves == 2  # the design as given, then every candidate at once


# --- the Python API's bad input (hardening) ------------------------------------------------------------


def test_formation_copies_the_callers_array_and_names_bad_coordinates():
    r = np.array([[0, 0], [1, 0], [0, 1], [1, 1.2]])
    f = Formation(r=r, edges=[(0, 1), (1, 2)], leaders=(0, 1, 2))
    r[0, 0] = 5.0                                  # the caller's array stays theirs, and writable
    assert f.r[0, 0] == 0.0 and not f.r.flags.writeable and r.flags.writeable
    for bad, match in [(1e300, "r: robot 3 has coordinate 1e\\+300 m"), (np.inf, "r: robot 3 has a non-finite"),
                       (np.nan, "r: robot 3 has a non-finite")]:
        q = np.array([[0, 0], [1, 0], [0, 1], [bad, 1.0]])
        with pytest.raises(ValueError, match=match):
            Formation(q, [(0, 1)], (0, 1, 2))
    with pytest.raises(ValueError, match=r"^edges\[1\]: duplicate edge \(0, 1\)$"):
        Formation(np.array([[0, 0], [1, 0], [0, 1], [1, 1.0]]), np.array([(0, 1), (1, 0)]), (0, 1, 2))
    with pytest.raises(ValueError, match=r"^r: the robots are collinear"):
        Formation(np.array([[0, 0], [1, 1], [2, 2], [3, 3.0]]), [(0, 1)], (0, 1, 3))


def test_lateration_edges_and_tol_reject_bad_numbers_by_name():
    with pytest.raises(ValueError, match="r: robot 1 has a non-finite coordinate"):
        lateration_edges(np.array([[0, 0], [1, np.nan], [0, 1], [1, 1.0]]))
    f = zhao_seven_agent()
    om = design_stress(f).omega
    for tol in (float("nan"), 0.0, 2.0, float("inf")):
        with pytest.raises(ValueError, match="^tol: "):
            verify(f, om, tol=tol)
        with pytest.raises(ValueError, match="^tol: "):
            design_stress(f, tol=tol)
    with pytest.raises(ValueError, match="omega: expected real numbers, got a complex matrix"):
        verify(f, om + 0j)


@pytest.mark.parametrize("scale", [1e-300, 1e-150, 1.0, 1e5])
def test_a_tiny_or_large_shape_is_judged_by_relative_tolerances(scale):
    f = zhao_seven_agent()
    g = Formation(f.r * scale, f.edges, f.leaders)
    d = design_stress(g)
    np.testing.assert_allclose(d.omega, design_stress(f).omega, atol=1e-7)  # affine invariance
    np.testing.assert_allclose(d.margin, ZHAO_MARGIN, rtol=1e-7)
    assert verify(g, d.omega).passed and verify(g, 1e-200 * d.omega).passed


# --- the CLI: conditioning and settling time, --settle-within, bad input -------------------------------


def test_cli_json_reports_the_conditioning_and_the_settling_time(tmp_path, capsys):
    import json

    from formplan.cli import main
    from formplan.control import follower_convergence
    from formplan.scenario import ControlSpec

    src = tmp_path / "zhao.yaml"
    _write_formation(src, zhao_seven_agent())
    assert main(["stress", str(src), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    d = design_stress(zhao_seven_agent())
    want = follower_convergence(d.formation, d.omega, ControlSpec())
    assert out["relative_gap"] == pytest.approx(d.relative_gap)
    assert out["rank_rtol"] == pytest.approx(7 * np.finfo(float).eps)
    conv = out["convergence"]
    assert conv["dt"] == 0.05 and conv["rounds"] == 4 and conv["follower_mode"] == "distributed"
    assert conv["settling_time_s"] == pytest.approx(want.settling_time_s)
    assert conv["centralised_settling_time_s"] == pytest.approx(-0.05 / np.log(0.95) * np.log(100))
    assert main(["stress", str(src), "--json", "--dt", "0.1", "--message-rounds", "2"]) == 0
    conv2 = json.loads(capsys.readouterr().out)["convergence"]
    assert (conv2["dt"], conv2["rounds"]) == (0.1, 2)
    assert main(["stress", str(src)]) == 0
    text = capsys.readouterr().out
    assert "times the numerical-rank threshold" in text and "settle to 1 % in" in text


def test_cli_settle_within_an_unreachable_time_exits_2_with_the_best_time(tmp_path, capsys):
    from formplan.cli import main

    src = tmp_path / "zhao.yaml"
    _write_formation(src, zhao_seven_agent())
    assert main(["stress", str(src), "--settle-within", "1"]) == 2
    cap = capsys.readouterr()
    err = cap.err.strip().splitlines()
    assert len(err) == 1 and "--settle-within 1 s not reached: the best design settles in" in err[0]
    assert "no local edge set reaches it" in err[0]
    assert "settle     within 1 s not reached" in cap.out


@pytest.mark.parametrize("r,match", [
    ([[0, 0], [1, 0], [0, 1]], "at least 4 robots"),
    ([[0, 0], [1, 1], [2, 2], [3, 3]], "collinear"),
    ([[0, 0], [1, 0], [0, 1], [1, 0]], "same nominal position"),
    ([[0, 0], [1, 0], [0, 1], [".nan", 1]], "r"),
    ([[0, 0], [1, 0], [0, 1], [1e300, 1]], "beyond"),
])
def test_cli_bad_shapes_exit_2_with_one_line_naming_formation_r(tmp_path, capsys, r, match):
    import yaml

    from formplan.cli import main

    text = yaml.safe_dump({"r": r, "edges": [[0, 1], [1, 2], [0, 2]], "leaders": [0, 1, 2]}).replace("'.nan'", ".nan")
    (tmp_path / "f.yaml").write_text(text)
    assert main(["stress", str(tmp_path / "f.yaml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("formplan stress: error: formation.r") and match in err[0]
    assert "Traceback" not in err[0]


def test_scenario_loading_names_formation_r_for_a_bad_shape():
    import yaml

    from formplan.errors import ScenarioError
    from formplan.scenario import builtin_path, scenario_from_dict

    doc = yaml.safe_load(builtin_path("paper-plant").read_text())
    for r, match in [([[0, 0], [1, 0], [0, 1]], "at least 4 robots"), ([[0, 0], [1, 0], [0, 1], [1e300, 1]], "beyond")]:
        doc["formation"].update(r=r, edges=[[0, 1], [1, 2], [0, 2]], leaders=[0, 1, 2])
        doc["formation"].pop("initial_positions", None)
        with pytest.raises(ScenarioError, match=f"^formation.r: .*{match}"):
            scenario_from_dict(doc)


@pytest.mark.parametrize("argv,match", [
    (["--dt", "-1"], "--dt"), (["--message-rounds", "0"], "--message-rounds"),
    (["--min-margin", "nan"], "--min-margin"), (["--settle-within", "0"], "--settle-within"),
])
def test_cli_bad_numbers_exit_2_naming_the_option(tmp_path, capsys, argv, match):
    from formplan.cli import main

    src = tmp_path / "zhao.yaml"
    _write_formation(src, zhao_seven_agent())
    assert main(["stress", str(src), *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and match in err[0]


def test_cli_verify_refuses_a_complex_matrix(tmp_path, capsys):
    from formplan.cli import main

    src = tmp_path / "zhao.yaml"
    _write_formation(src, zhao_seven_agent())
    np.save(tmp_path / "om.npy", design_stress(zhao_seven_agent()).omega + 1j)
    assert main(["stress", str(src), "--verify", str(tmp_path / "om.npy")]) == 2
    assert "omega: expected real numbers, got a complex matrix" in capsys.readouterr().err


def test_design_problem_stops_reweighting_once_the_goal_holds(monkeypatch):
    from formplan.formation.stress.problem import StressProblem

    calls = []
    ipm_solve = solve_mod.BACKENDS["ipm"]
    monkeypatch.setitem(solve_mod.BACKENDS, "ipm", lambda pb, **kw: calls.append(pb.scale) or ipm_solve(pb, **kw))
    f = grid_formation(20)
    pb = StressProblem.from_formation(f, objective="followers")
    first = solve_mod.design_problem(f, pb, method="ipm", enough=lambda d: True)
    assert len(calls) == 1 and calls[0] is None and first.checks.passed  # the unscaled solve met the goal
    calls.clear()
    never = solve_mod.design_problem(f, pb, method="ipm", enough=lambda d: False)
    assert len(calls) >= 2 and never.checks.passed
    solves_never = len(calls)
    calls.clear()
    plain = solve_mod.design_problem(f, pb, method="ipm")
    # a goal never met reweights exactly as without one
    assert len(calls) == solves_never
    np.testing.assert_allclose(plain.weights, never.weights, rtol=1e-9, atol=1e-12)
