//! The hand-written Jacobians of the hot sensor edges (`SensorModel::error_jacobian` chained
//! with the abstract sensor's derivatives in `sensors::jacobian`) against the automatic
//! derivative of the same error function, and against central finite differences, over random
//! poses, placements, parameters, readings and correlated covariances (property-based), with
//! every variable free and with each one fixed; and the cases they must decline.

use proptest::prelude::*;
use roamfree_core::manifold::Domain;
use roamfree_core::sensors::absolute_position::AbsolutePosition;
use roamfree_core::sensors::diff_drive::DiffDrive;
use roamfree_core::sensors::fixed_feature_position::FixedFeaturePosition;
use roamfree_core::sensors::fixed_feature_range_bearing::FixedFeatureRangeBearing;
use roamfree_core::sensors::generic_odometer::GenericOdometer;
use roamfree_core::sensors::{
    EdgeLayout, PoseInputs, SensorEdge, SensorModel, Slot, DISPLACEMENT_DOMAIN, MISALIGNMENT_DOMAIN,
};
use roamfree_core::solve::{AutoDiffFactor, Residual, Variable, Whitener};
use roamfree_core::testing::sensors::{random_poses, random_reading, random_values};
use roamfree_core::testing::{check_factor_jacobians, check_hand_written_jacobian, SampleRng};

/// Agreement with the dual numbers: both are exact, so only rounding separates them.
const AGAINST_AUTODIFF: f64 = 1e-9;
/// Agreement with central differences of step 1e-6 (truncation ~1e-12 · third derivative,
/// rounding ~1e-16/1e-6): the suite's usual tolerance.
const AGAINST_FINITE_DIFFERENCES: f64 = 1e-6;

/// One reading of `model` over random poses (at pose nodes), placement and parameters, with a
/// random correlated covariance; variable `fixed` (if any) held fixed.
fn case<M: SensorModel + Clone>(
    model: M,
    seed: u64,
    reading_len: usize,
    fixed: Option<usize>,
) -> (AutoDiffFactor<SensorEdge<M>>, Vec<Variable>) {
    let mut rng = SampleRng::new(seed);
    let spec = model.spec().clone();
    let (times, poses) = random_poses(&mut rng, spec.order.pose_count());
    let z = random_reading(&model, reading_len, &mut rng);
    let values = random_values(&model, poses.last().unwrap(), &mut rng);
    let mut domains = vec![DISPLACEMENT_DOMAIN, MISALIGNMENT_DOMAIN];
    domains.extend(spec.parameters.iter().map(|p| p.domain));
    let slots = domains.iter().map(|&domain| Slot { domain, weights: vec![1.0] }).collect();
    let layout = EdgeLayout { poses: PoseInputs::Nodes(times), slots };
    let mut variables: Vec<Variable> = poses.into_iter().map(|p| Variable::new(Domain::SE3, p, false)).collect();
    variables.extend(domains.iter().zip(values).map(|(&d, v)| Variable::new(d, v, false)));
    if let Some(i) = fixed {
        variables[i].fixed = true;
    }
    let n = spec.error_dim(z.len());
    let whitener = Whitener::from_covariance(&rng.spd_matrix(n, 0.1), n).expect("a random SPD covariance");
    let ids = (0..variables.len()).collect();
    (AutoDiffFactor::new(SensorEdge { model, z, layout }, ids, whitener), variables)
}

fn check_model<M: SensorModel + Clone>(model: M, seed: u64, reading_len: usize) {
    let variable_count = model.spec().order.pose_count() + 2 + model.spec().parameters.len();
    for fixed in [None].into_iter().chain((0..variable_count).map(Some)) {
        let (factor, variables) = case(model.clone(), seed, reading_len, fixed);
        let refs: Vec<&Variable> = variables.iter().collect();
        check_hand_written_jacobian(&factor, &refs, AGAINST_AUTODIFF).unwrap();
        check_factor_jacobians(&factor, &refs, AGAINST_FINITE_DIFFERENCES).unwrap();
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, ..ProptestConfig::default() })]

    #[test]
    fn diff_drive_matches_autodiff(seed in any::<u64>()) {
        check_model(DiffDrive, seed, 2);
    }

    #[test]
    fn generic_odometer_matches_autodiff(seed in any::<u64>()) {
        check_model(GenericOdometer, seed, 6);
    }

    #[test]
    fn absolute_position_matches_autodiff(seed in any::<u64>()) {
        check_model(AbsolutePosition, seed, 3);
    }

    #[test]
    fn fixed_feature_position_matches_autodiff(seed in any::<u64>()) {
        check_model(FixedFeaturePosition, seed, 3);
    }

    #[test]
    fn spatial_range_bearing_matches_autodiff(seed in any::<u64>()) {
        check_model(FixedFeatureRangeBearing, seed, 3);
    }

    #[test]
    fn planar_range_bearing_matches_autodiff(seed in any::<u64>()) {
        check_model(FixedFeatureRangeBearing, seed, 2);
    }
}

/// Straight-line motion: ⊟ between the two poses is at the identity, where `log` and `J_l⁻¹`
/// switch to their series; the chain rule must hold there too.
fn check_without_rotation<M: SensorModel + Clone>(model: M, seed: u64, reading_len: usize) {
    let (factor, mut variables) = case(model, seed, reading_len, None);
    let orientation = variables[0].value[3..7].to_vec();
    variables[1].value[3..7].copy_from_slice(&orientation);
    let refs: Vec<&Variable> = variables.iter().collect();
    check_hand_written_jacobian(&factor, &refs, AGAINST_AUTODIFF).unwrap();
    check_factor_jacobians(&factor, &refs, AGAINST_FINITE_DIFFERENCES).unwrap();
}

#[test]
fn order_one_edges_match_autodiff_without_rotation_between_poses() {
    for seed in 0..8 {
        check_without_rotation(DiffDrive, seed, 2);
        check_without_rotation(GenericOdometer, seed, 6);
    }
}

/// A hand-written Jacobian is declined, and the factor's automatic one is right.
fn declines<M: SensorModel>(factor: &AutoDiffFactor<SensorEdge<M>>, variables: &[Variable]) {
    let refs: Vec<&Variable> = variables.iter().collect();
    let error = check_hand_written_jacobian(factor, &refs, AGAINST_AUTODIFF).unwrap_err();
    assert!(error.to_string().contains("no hand-written Jacobian"), "{error}");
    check_factor_jacobians(factor, &refs, AGAINST_FINITE_DIFFERENCES).unwrap();
}

/// The cases without a hand-written Jacobian decline it (and the factor differentiates
/// automatically): an interpolated reading, a time-varying parameter.
#[test]
fn unsupported_cases_fall_back_to_autodiff() {
    let (mut factor, variables) = case(AbsolutePosition, 1, 3, None);
    let PoseInputs::Nodes(times) = factor.residual.layout.poses.clone() else { unreachable!() };
    let mut two_poses = variables.clone();
    let mut other = variables[0].clone();
    other.value[0] += 0.3;
    two_poses.insert(1, other);
    factor = AutoDiffFactor::new(
        SensorEdge {
            model: AbsolutePosition,
            z: factor.residual.z.clone(),
            layout: EdgeLayout {
                poses: PoseInputs::Interpolated {
                    t: times[0] + 0.01,
                    t_a: times[0],
                    t_b: times[0] + 0.05,
                    with_delay: false,
                },
                slots: factor.residual.layout.slots.clone(),
            },
        },
        (0..two_poses.len()).collect(),
        Whitener::identity(3),
    );
    declines(&factor, &two_poses);

    let (mut factor, mut variables) = case(DiffDrive, 3, 2, None);
    // the wheel radius as two samples of a time-varying parameter
    let radius = variables[4].clone();
    variables.insert(5, radius);
    factor.residual.layout.slots[2].weights = vec![0.5, 0.5];
    let factor = AutoDiffFactor::new(factor.residual, (0..variables.len()).collect(), Whitener::identity(6));
    declines(&factor, &variables);
    assert_eq!(factor.residual.dim(), 6);
}
