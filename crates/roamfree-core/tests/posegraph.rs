//! Pose graphs: the relative-pose factors against closed forms, their hand-written Jacobians
//! against central differences (the generic suite) and against automatic differentiation of
//! the generic error, the g2o reader and writer (round trips, malformed input), and solves of
//! the real benchmark files against GTSAM's values.
//!
//! Reference values not computed by roamfree: the optimum costs of tinyGrid3D, smallGrid3D and
//! intel are the "GTSAM error at optimum" column of the pose-graph README (§5b, 6 significant
//! digits); the costs at the file vertices were computed with the `gtsam` 4.3.0 wheel
//! (`readG2o`, `graph.error(initial)`), which `tests/test_g2o.py` re-checks whenever `gtsam` is
//! importable; cubicle's count of indefinite information matrices is the README's (§6).
//!
//! The data are read from `$ROAMFREE_DATA/pose_graphs` or else `<repository>/../shared/data/pose_graphs`.

use std::f64::consts::PI;
use std::path::PathBuf;

use nalgebra::{DVector, Matrix3, Matrix4, Matrix6, UnitQuaternion, Vector3};
use roamfree_core::manifold::{so3, Domain, Scalar};
use roamfree_core::posegraph::information::square_root;
use roamfree_core::posegraph::{
    between_error, g2o, Between2, Between3, IndefiniteInformation, PoseGraph, PoseGraphError, PoseGraphOptions,
};
use roamfree_core::solve::{
    AutoDiffFactor, Factor, Residual, SolverMethod, SolverOptions, Termination, Variable, Whitener,
};
use roamfree_core::testing::{check_factor_jacobians, random_point, SampleRng};

fn data_dir() -> PathBuf {
    let candidates: Vec<PathBuf> = match std::env::var_os("ROAMFREE_DATA") {
        Some(dir) => vec![PathBuf::from(dir).join("pose_graphs")],
        None => vec![PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/pose_graphs")],
    };
    candidates.iter().find(|p| p.join("README.md").exists()).cloned().unwrap_or_else(|| {
        panic!("pose-graph data not found: looked in {candidates:?} (set ROAMFREE_DATA to the shared data folder)")
    })
}

fn load(name: &str) -> PoseGraph {
    PoseGraph::load(data_dir().join(name), &PoseGraphOptions::default()).unwrap()
}

fn lm(max_iterations: usize) -> SolverOptions {
    SolverOptions { method: SolverMethod::LevenbergMarquardt, max_iterations, ..SolverOptions::default() }
}

// --- closed forms ---------------------------------------------------------------------------

fn se2_matrix(x: &[f64]) -> Matrix3<f64> {
    let (s, c) = x[2].sin_cos();
    Matrix3::new(c, -s, x[0], s, c, x[1], 0.0, 0.0, 1.0)
}

fn se2_from_matrix(m: &Matrix3<f64>) -> Vec<f64> {
    vec![m[(0, 2)], m[(1, 2)], m[(1, 0)].atan2(m[(0, 0)])]
}

/// `Exp` of a planar twist `[ρ; θ]`, by the textbook formula `t = V(θ) ρ`.
fn se2_exp(xi: [f64; 3]) -> Matrix3<f64> {
    let t = xi[2];
    // 1 − cos θ = 2 sin²(θ/2): no cancellation at tiny θ
    let (a, b) = (t.sin() / t, 2.0 * (0.5 * t).sin().powi(2) / t);
    let p = [a * xi[0] - b * xi[1], b * xi[0] + a * xi[1]];
    se2_matrix(&[p[0], p[1], t])
}

fn se3_matrix(x: &[f64]) -> Matrix4<f64> {
    let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(x[3], x[4], x[5], x[6]));
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(q.to_rotation_matrix().matrix());
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(&Vector3::new(x[0], x[1], x[2]));
    m
}

fn se3_from_matrix(m: &Matrix4<f64>) -> Vec<f64> {
    let r = nalgebra::Rotation3::from_matrix_unchecked(m.fixed_view::<3, 3>(0, 0).into_owned());
    let q = UnitQuaternion::from_rotation_matrix(&r);
    vec![m[(0, 3)], m[(1, 3)], m[(2, 3)], q.w, q.i, q.j, q.k]
}

/// `Exp` of a spatial twist `[v; ω]` (translation first): `(J_l(ω) v, exp(ω))`, the left
/// Jacobian being the integral checked against quadrature in `manifold_axioms.rs`.
fn se3_exp(xi: [f64; 6]) -> Matrix4<f64> {
    let w = Vector3::new(xi[3], xi[4], xi[5]);
    let t = so3::left_jacobian(&w) * Vector3::new(xi[0], xi[1], xi[2]);
    let q = UnitQuaternion::from_scaled_axis(w);
    se3_matrix(&[t.x, t.y, t.z, q.w, q.i, q.j, q.k])
}

fn vars(a: &[f64], b: &[f64], domain: Domain) -> [Variable; 2] {
    [Variable::new(domain, a.to_vec(), false), Variable::new(domain, b.to_vec(), false)]
}

#[test]
fn se2_error_is_zero_at_the_exact_relative_pose_and_the_twist_of_the_discrepancy() {
    let xi = [1.0, 2.0, PI / 2.0];
    let z = [3.0, 0.0, 0.3];
    // X_j = X_i Z: pose (1, 5) at heading π/2 + 0.3
    let exact = se2_from_matrix(&(se2_matrix(&xi) * se2_matrix(&z)));
    assert!((exact[0] - 1.0).abs() < 1e-12 && (exact[1] - 5.0).abs() < 1e-12);
    let factor = Between2::new(0, 1, z, Matrix3::identity());
    let [a, b] = vars(&xi, &exact, Domain::SE2);
    assert!(factor.residual(&[&a, &b]).amax() < 1e-14);
    // X_j = X_i Z Exp(ξ): the error is ξ, for headings across ±π too
    for twist in [[0.4, -0.2, 0.5], [-1.0, 0.7, 3.0], [0.3, 0.1, -2.9], [1e-3, 2e-3, 1e-9]] {
        let xj = se2_from_matrix(&(se2_matrix(&xi) * se2_matrix(&z) * se2_exp(twist)));
        let [a, b] = vars(&xi, &xj, Domain::SE2);
        let e = factor.residual(&[&a, &b]);
        let generic = between_error(&xi, &xj, &z);
        for k in 0..3 {
            assert!((e[k] - twist[k]).abs() < 1e-12, "ξ = {twist:?}, e = {e}");
            assert!((generic[k] - twist[k]).abs() < 1e-12, "generic e = {generic:?}");
        }
    }
}

#[test]
fn se3_error_is_zero_at_the_exact_relative_pose_and_the_twist_of_the_discrepancy() {
    let mut rng = SampleRng::new(3);
    let xi = random_point(Domain::SE3, &mut rng);
    let z = random_point(Domain::SE3, &mut rng);
    let exact = se3_from_matrix(&(se3_matrix(&xi) * se3_matrix(&z)));
    let factor = Between3::new(0, 1, &z, Matrix6::identity());
    let [a, b] = vars(&xi, &exact, Domain::SE3);
    assert!(factor.residual(&[&a, &b]).amax() < 1e-12);
    for twist in [
        [0.4, -0.2, 0.5, 0.1, -0.3, 0.2],
        [1.0, 2.0, -1.5, 0.0, 0.0, 3.0],
        [-0.3, 0.8, 0.1, 1.2, 1.0, -1.9],
        [1e-4, -2e-4, 3e-4, 1e-8, 2e-8, -1e-8],
    ] {
        let xj = se3_from_matrix(&(se3_matrix(&xi) * se3_matrix(&z) * se3_exp(twist)));
        let [a, b] = vars(&xi, &xj, Domain::SE3);
        let e = factor.residual(&[&a, &b]);
        let generic = between_error(&xi, &xj, &z);
        for k in 0..6 {
            assert!((e[k] - twist[k]).abs() < 1e-10, "ξ = {twist:?}, e = {e}");
            assert!((generic[k] - twist[k]).abs() < 1e-10, "generic e = {generic:?}");
        }
    }
}

/// ½‖W e‖² is ½ eᵀ Ω e for a correlated Ω, by hand.
#[test]
fn cost_is_half_the_information_weighted_squared_error() {
    let omega = Matrix3::new(4.0, 1.0, 0.5, 1.0, 3.0, -0.2, 0.5, -0.2, 9.0);
    let (w, repaired) = square_root(&omega, 2, IndefiniteInformation::Reject).unwrap();
    assert!(!repaired);
    let z = [1.0, 0.0, 0.0];
    // X_j = X_i Z Exp([0.1, -0.2, 0.05])
    let twist = [0.1, -0.2, 0.05];
    let xj = se2_from_matrix(&(se2_matrix(&z) * se2_exp(twist)));
    let factor = Between2::new(0, 1, z, w);
    let [a, b] = vars(&[0.0; 3], &xj, Domain::SE2);
    let r = factor.residual(&[&a, &b]);
    let e = Vector3::from(twist);
    let by_hand = 0.5 * (e.transpose() * omega * e)[(0, 0)];
    assert!((0.5 * r.norm_squared() - by_hand).abs() < 1e-14 * by_hand, "{} vs {by_hand}", 0.5 * r.norm_squared());
}

// --- Jacobians ------------------------------------------------------------------------------

/// `between_error` as a [`Residual`], differentiated automatically.
struct GenericBetween(Vec<f64>);

impl Residual for GenericBetween {
    fn dim(&self) -> usize {
        if self.0.len() == 3 {
            3
        } else {
            6
        }
    }
    fn evaluate<T: Scalar>(&self, x: &[Vec<T>]) -> DVector<T> {
        let z: Vec<T> = self.0.iter().map(|&v| T::cst(v)).collect();
        DVector::from_vec(between_error(&x[0], &x[1], &z))
    }
    fn name(&self) -> &'static str {
        "generic_between"
    }
}

/// Measurements and poses: random, near-exact (error at the small-angle series), and with a
/// rotation error near π; information random SPD.
fn check_jacobians(domain: Domain, seed: u64) {
    let mut rng = SampleRng::new(seed);
    let n = domain.tangent_dim();
    for case in 0..60 {
        let xi = random_point(domain, &mut rng);
        let z = random_point(domain, &mut rng);
        let exact = domain.compose(&xi, &z);
        let size = [1.0, 1e-6, 0.3, 2.9][case % 4];
        let mut twist = rng.normal_vector(n, size);
        if case % 4 == 3 {
            // rotation error of angle 2.8–3 rad: far from the series, near the cut at π
            let r = rng.rotation_vector(2.8, 3.0);
            match domain {
                Domain::SE2 => twist[2] = if case % 8 == 3 { 2.9 } else { -2.9 },
                _ => twist[3..].copy_from_slice(&r),
            }
        }
        let xj = domain.plus(&exact, &twist);
        let omega = rng.spd_matrix(n, 3.0);
        let sqrt = omega.clone().cholesky().unwrap().l().transpose();
        let factor: Box<dyn Factor> = if n == 3 {
            Box::new(Between2::new(0, 1, [z[0], z[1], z[2]], Matrix3::from_iterator(sqrt.iter().copied())))
        } else {
            Box::new(Between3::new(0, 1, &z, Matrix6::from_iterator(sqrt.iter().copied())))
        };
        for fixed in [[false, false], [true, false], [false, true]] {
            let a = Variable::new(domain, xi.clone(), fixed[0]);
            let b = Variable::new(domain, xj.clone(), fixed[1]);
            check_factor_jacobians(factor.as_ref(), &[&a, &b], 1e-6)
                .unwrap_or_else(|e| panic!("case {case} (twist {twist:?}, fixed {fixed:?}): {e}"));
        }
        // against automatic differentiation of the generic error (unwhitened: W = I)
        let plain: Box<dyn Factor> = if n == 3 {
            Box::new(Between2::new(0, 1, [z[0], z[1], z[2]], Matrix3::identity()))
        } else {
            Box::new(Between3::new(0, 1, &z, Matrix6::identity()))
        };
        let auto = AutoDiffFactor::new(GenericBetween(z.clone()), vec![0, 1], Whitener::identity(n));
        let [a, b] = vars(&xi, &xj, domain);
        let (mine, theirs) = (plain.linearize(&[&a, &b]), auto.linearize(&[&a, &b]));
        assert!((&mine.residual - &theirs.residual).amax() < 1e-12, "case {case}: residuals differ");
        for k in 0..2 {
            let (jm, ja) = (mine.jacobians[k].as_ref().unwrap(), theirs.jacobians[k].as_ref().unwrap());
            let scale = 1.0f64.max(ja.amax());
            assert!((jm - ja).amax() < 1e-9 * scale, "case {case}, block {k}:\nanalytic {jm}\nautomatic {ja}");
        }
    }
}

#[test]
fn se2_between_jacobians_match_central_differences_and_automatic_differentiation() {
    check_jacobians(Domain::SE2, 17);
}

#[test]
fn se3_between_jacobians_match_central_differences_and_automatic_differentiation() {
    check_jacobians(Domain::SE3, 23);
}

// --- information matrices -----------------------------------------------------------------

#[test]
fn indefinite_information_is_rejected_or_repaired_as_asked() {
    // z–roll coupling as in cubicle.g2o: eigenvalues 10 ± 60 on that pair
    let mut omega = Matrix6::identity() * 10.0;
    omega[(2, 3)] = 60.0;
    omega[(3, 2)] = 60.0;
    let err = square_root(&omega, 3, IndefiniteInformation::Reject).unwrap_err();
    assert!(err.to_string().contains("-5.0000e1"), "{err}");
    let (w, repaired) = square_root(&omega, 3, IndefiniteInformation::NearestPsd).unwrap();
    assert!(repaired);
    // nearest PSD: eigenvalue −50 → 0, 70 kept, along (e₂ ± e₃)/√2
    let mut expected = Matrix6::identity() * 10.0;
    for (r, c, v) in [(2, 2, 35.0), (3, 3, 35.0), (2, 3, 35.0), (3, 2, 35.0)] {
        expected[(r, c)] = v;
    }
    assert!((w.transpose() * w - expected).amax() < 1e-10, "{}", w.transpose() * w);
    let (w, _) = square_root(&omega, 3, IndefiniteInformation::BlockDiagonal).unwrap();
    assert!((w.transpose() * w - Matrix6::identity() * 10.0).amax() < 1e-12);
}

#[test]
fn cubicle_reports_its_indefinite_edges_and_loads_when_asked_to_repair_them() {
    let path = data_dir().join("cubicle.g2o");
    let err = PoseGraph::load(&path, &PoseGraphOptions::default()).err().expect("cubicle must be refused");
    let PoseGraphError::Information { line, count, edges, .. } = &err else { panic!("{err}") };
    assert_eq!((*count, *edges), (5021, 16869), "{err}");
    assert!(*line > 5750, "an EDGE line: {err}");
    for option in [IndefiniteInformation::NearestPsd, IndefiniteInformation::BlockDiagonal] {
        let problem = PoseGraph::load(&path, &PoseGraphOptions { indefinite_information: option }).unwrap();
        assert_eq!(problem.repaired_edges(), 5021);
        assert!(problem.cost().is_finite() && problem.cost() > 0.0);
    }
}

// --- g2o files ------------------------------------------------------------------------------

fn same_graph(a: &g2o::G2oGraph, b: &g2o::G2oGraph) {
    assert_eq!(
        (a.kind, a.vertices.len(), a.edges.len(), &a.fixed),
        (b.kind, b.vertices.len(), b.edges.len(), &b.fixed)
    );
    for (u, v) in a.vertices.iter().zip(&b.vertices) {
        assert_eq!(u.id, v.id);
        assert!(u.value.iter().zip(&v.value).all(|(x, y)| (x - y).abs() <= 4.0 * f64::EPSILON * x.abs().max(1.0)));
    }
    for (e, f) in a.edges.iter().zip(&b.edges) {
        assert_eq!((e.from, e.to), (f.from, f.to));
        assert!(e
            .measurement
            .iter()
            .zip(&f.measurement)
            .all(|(x, y)| (x - y).abs() <= 4.0 * f64::EPSILON * x.abs().max(1.0)));
        assert_eq!(e.information, f.information);
    }
}

#[test]
fn load_save_load_gives_the_same_graph_in_2d_and_3d() {
    for name in ["intel.g2o", "tinyGrid3D.g2o", "parking-garage.g2o"] {
        let mut problem = load(name);
        let text = problem.to_g2o_string();
        same_graph(problem.source(), &g2o::parse(&text).unwrap());
        // after a solve the file carries the optimized poses, bit for bit (up to the quaternion's renormalization)
        problem.optimize(&lm(3)).unwrap();
        let dir = std::env::temp_dir().join(format!("roamfree-posegraph-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(name);
        problem.save(&path).unwrap();
        let again = PoseGraph::load(&path, &PoseGraphOptions::default()).unwrap();
        for ((i, x), (j, y)) in problem.poses().iter().zip(again.poses()) {
            assert_eq!(*i, j);
            assert!(x.iter().zip(y).all(|(a, b)| (a - b).abs() <= 4.0 * f64::EPSILON * a.abs().max(1.0)), "{name} {i}");
        }
        assert!((again.cost() - problem.cost()).abs() <= 1e-12 * problem.cost());
        std::fs::remove_file(&path).unwrap();
    }
}

#[test]
fn quaternions_are_x_y_z_w_in_the_file_and_w_x_y_z_in_the_core() {
    let text = "VERTEX_SE3:QUAT 0 1 2 3 0 0 0 1\nVERTEX_SE3:QUAT 1 0 0 0 0 0 0.70710678 0.70710678\n\
                EDGE_SE3:QUAT 1 0 0 0 1 0 0 0.6 0.8 1 0 0 0 0 0 1 0 0 0 0 1 0 0 0 1 0 0 1 0 1\n";
    let g = g2o::parse(text).unwrap();
    assert_eq!(g.vertices[0].value, vec![1.0, 2.0, 3.0, 1.0, 0.0, 0.0, 0.0]);
    let q = &g.vertices[1].value[3..];
    assert!((q[0] - 0.5f64.sqrt()).abs() < 1e-15 && (q[3] - 0.5f64.sqrt()).abs() < 1e-15, "normalized: {q:?}");
    assert_eq!(g.edges[0].measurement, vec![0.0, 0.0, 1.0, 0.8, 0.0, 0.0, 0.6]);
    assert_eq!((g.edges[0].from, g.edges[0].to), (1, 0), "i > j is kept as written");
    assert!(g2o::to_string(&g, &[g.vertices[0].value.clone(), g.vertices[1].value.clone()])
        .contains("EDGE_SE3:QUAT 1 0 0 0 1 0 0 0.6 0.8 1 0 0 0 0 0 1"));
}

#[test]
fn malformed_files_get_errors_that_name_the_line() {
    let v = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\n";
    let info = "1 0 0 1 0 1";
    for (text, wanted) in [
        (format!("{v}EDGE_SE2 0 1 1 0 0 1 0 0 1 0\n"), "line 3: EDGE_SE2: expected two ids and 9 numbers"),
        (format!("{v}EDGE_SE2 0 1 1 zero 0 {info}\n"), "line 3: EDGE_SE2: value 2 (y) 'zero' is not a number"),
        (format!("{v}EDGE_SE2 0 1 1 0 nan {info}\n"), "line 3: EDGE_SE2: value 3 (theta) is NaN"),
        (format!("{v}EDGE_SE2 0 7 1 0 0 {info}\n"), "line 3: EDGE_SE2 0 7: vertex 7 has no VERTEX line"),
        (format!("{v}EDGE_SE2 1 1 1 0 0 {info}\n"), "line 3: EDGE_SE2 1 1: an edge from a vertex to itself"),
        (format!("{v}VERTEX_SE2 0 5 5 0\n"), "line 3: vertex 0 is given twice (first at line 1)"),
        (format!("{v}VERTEX_SE2 -2 5 5 0\n"), "line 3: VERTEX_SE2: id '-2' is not a non-negative integer"),
        (format!("{v}VERTEX_SE3:QUAT 2 0 0 0 0 0 0 1\n"), "line 3: VERTEX_SE3:QUAT in a 2-D file"),
        ("VERTEX_SE3:QUAT 0 0 0 0 0 0 0 0\n".to_string(), "line 1: VERTEX_SE3:QUAT: quaternion has zero norm"),
        ("VERTEX_SE3:QUAT 0 0 0 0 0 0 0 2\n".to_string(), "line 1: VERTEX_SE3:QUAT: quaternion norm is 2"),
        (format!("EDGE_SE2 0 1 1 0 0 {info}\n"), "no VERTEX_SE2 line: the file has 1 edges but no initial values"),
        ("# nothing\n".to_string(), "not a pose graph"),
    ] {
        let err = g2o::parse(&text).expect_err(&text).to_string();
        assert!(err.contains(wanted), "{text:?}: got '{err}', wanted '{wanted}'");
    }
    let err = PoseGraph::load("/nonexistent/graph.g2o", &PoseGraphOptions::default()).err().unwrap().to_string();
    assert!(err.starts_with("/nonexistent/graph.g2o: "), "{err}");
}

#[test]
fn unknown_tags_are_skipped_and_counted_and_fix_lines_choose_the_gauge() {
    let text = "# comment\nVERTEX_SE2 4 0 0 7\nVERTEX_SE2 9 1 0 0\nVERTEX_XY 20 1 1\nEDGE_SE2_XY 4 20 1 1 1 0 1\n\
                PARAMS_SE2OFFSET 0 0 0 0\nVERTEX_XY 21 2 2\nFIX 9\nEDGE_SE2 9 4 -1 0 0 1 0 0 1 0 1\n";
    let g = g2o::parse(text).unwrap();
    let counts: Vec<(&str, usize)> = g.skipped.iter().map(|(k, v)| (k.as_str(), *v)).collect();
    assert_eq!(counts, vec![("EDGE_SE2_XY", 1), ("PARAMS_SE2OFFSET", 1), ("VERTEX_XY", 2)]);
    assert!((g.vertices[0].value[2] - (7.0 - 2.0 * PI)).abs() < 1e-15, "heading wrapped");
    let problem = PoseGraph::from_g2o(g, &PoseGraphOptions::default()).unwrap();
    assert_eq!(problem.fixed_ids(), vec![9]);
    assert!(problem.to_g2o_string().contains("\nFIX 9\n"));
    let plain = g2o::parse("VERTEX_SE2 4 0 0 0\nVERTEX_SE2 9 1 0 0\nEDGE_SE2 9 4 -1 0 0 1 0 0 1 0 1\n").unwrap();
    assert_eq!(PoseGraph::from_g2o(plain, &PoseGraphOptions::default()).unwrap().fixed_ids(), vec![4], "first vertex");
}

// --- solves ---------------------------------------------------------------------------------

/// GTSAM 4.3.0 `graph.error(initial)` after `readG2o` of each file (no prior).
const GTSAM_ERROR_AT_FILE_VERTICES: [(&str, f64); 3] =
    [("tinyGrid3D.g2o", 143.31787355350406), ("smallGrid3D.g2o", 83894.33343553309), ("intel.g2o", 276.9978977821005)];

#[test]
fn cost_at_the_file_vertices_is_gtsams_error() {
    for (name, gtsam) in GTSAM_ERROR_AT_FILE_VERTICES {
        let cost = load(name).cost();
        assert!((cost - gtsam).abs() <= 1e-9 * gtsam, "{name}: {cost} vs GTSAM {gtsam}");
    }
}

/// Levenberg-Marquardt from the file's vertices reaches GTSAM's optimum ("GTSAM error at
/// optimum", README §5b). The references have 6 significant digits: the tolerance is half a
/// unit of their last digit. The solve must stop by a convergence rule, not the budget.
#[test]
fn levenberg_marquardt_reaches_gtsams_optimum_on_the_grids_and_intel() {
    for (name, optimum, half_unit) in
        [("tinyGrid3D.g2o", 9.31391, 5e-6), ("smallGrid3D.g2o", 517.925, 5e-4), ("intel.g2o", 22.5021, 5e-5)]
    {
        let mut problem = load(name);
        let stats = problem.optimize(&lm(100)).unwrap();
        assert!(
            (stats.final_cost - optimum).abs() <= half_unit,
            "{name}: {} vs {optimum} after {} iterations ({:?})",
            stats.final_cost,
            stats.iterations,
            stats.termination
        );
        assert!((problem.cost() - stats.final_cost).abs() <= 1e-12 * optimum, "stats report the cost at the poses");
        assert!(
            matches!(stats.termination, Termination::CostConverged | Termination::StepConverged),
            "{name}: stopped by {:?} after {} iterations",
            stats.termination,
            stats.iterations
        );
        assert!(stats.iterations < 100 && stats.initial_cost > stats.final_cost);
        let first = problem.fixed_ids()[0];
        let start = &problem.source().vertices[0];
        assert_eq!((first, problem.poses()[0].1), (start.id, start.value.as_slice()), "gauge vertex held fixed");
    }
}

#[test]
fn a_budget_of_one_iteration_is_reported_as_such() {
    let mut problem = load("smallGrid3D.g2o");
    let stats = problem.optimize(&lm(1)).unwrap();
    assert_eq!((stats.iterations, stats.termination), (1, Termination::MaxIterations));
    assert!(stats.final_cost < stats.initial_cost);
    problem.reset();
    assert!((problem.cost() - GTSAM_ERROR_AT_FILE_VERTICES[1].1).abs() < 1e-9 * GTSAM_ERROR_AT_FILE_VERTICES[1].1);
}
