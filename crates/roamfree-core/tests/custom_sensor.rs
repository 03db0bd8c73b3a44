//! A sensor model written outside the core — one type and its registration, nothing else —
//! goes through the generic sensor suite and calibrates its parameter in a small problem; and a
//! numeric (finite-difference) sensor agrees with the automatic derivatives of the same model.

use std::sync::Arc;

use nalgebra::{DMatrix, DVector};
use roamfree_core::manifold::{Domain, Scalar};
use roamfree_core::sensors::{
    registry, Evaluation, NumericSensor, Order, ParameterSpec, SensorKind, SensorModel, SensorSpec,
};
use roamfree_core::solve::Variable;
use roamfree_core::testing::sensors::{check_sensor_model, factor_for, random_poses, random_values};
use roamfree_core::testing::SampleRng;
use roamfree_core::{FusionProblem, ProblemConfig};

/// Range from the sensor to a beacon at an unknown world position (a UWB anchor).
#[derive(Clone, Copy, Debug)]
struct RangeToBeacon;

const PARAMETERS: &[ParameterSpec] =
    &[ParameterSpec::required("beacon", Domain::Euclidean(3), &[3.0, -2.0, 1.5], "beacon position in W (m)")];

static SPEC: SensorSpec = SensorSpec::new("RANGE_TO_BEACON", "range to a beacon", "[range] (m)", &[1], Order::Pose)
    .with_parameters(PARAMETERS);

impl SensorModel for RangeToBeacon {
    fn spec(&self) -> &SensorSpec {
        &SPEC
    }

    fn error<T: Scalar>(&self, r: &Evaluation<'_, T>) -> DVector<T> {
        DVector::from_element(1, (r.parameters.vector3("beacon") - r.state.position).norm() - r.z(0))
    }
}

#[test]
fn a_model_defined_in_a_test_file_passes_the_generic_suite() {
    check_sensor_model(&RangeToBeacon, 7, 12).unwrap();
}

#[test]
fn a_model_defined_in_a_test_file_calibrates_its_beacon() {
    let beacon = [3.0, -2.0, 1.5];
    let mut p = FusionProblem::new(ProblemConfig::default()).unwrap();
    p.add_sensor("odo", "GENERIC_ODOMETER", true).unwrap();
    p.add_sensor_of_kind("uwb", Arc::new(RangeToBeacon), false).unwrap();
    p.add_parameter("uwb_beacon", Domain::Euclidean(3), &[0.0, 0.0, 3.0], false).unwrap();
    // a robot turning at 0.3 rad/s at 1 m/s, exactly as its odometer says: poses on a circle
    let (dt, odo) = (0.1, [1.0, 0.0, 0.0, 0.0, 0.0, 0.3]);
    let odo_cov = DMatrix::identity(6, 6) * 1e-6;
    for k in 1..=200 {
        let t = k as f64 * dt;
        p.add_measurement("odo", t, &odo, &odo_cov).unwrap();
        if k % 2 == 0 {
            let pose = p.graph().pose_at(t).unwrap();
            let range =
                ((beacon[0] - pose[0]).powi(2) + (beacon[1] - pose[1]).powi(2) + (beacon[2] - pose[2]).powi(2)).sqrt();
            p.add_measurement("uwb", t, &[range], &(DMatrix::identity(1, 1) * 1e-4)).unwrap();
        }
    }
    p.estimate(50).unwrap();
    let estimate = p.get_parameter("uwb_beacon").unwrap();
    // noise-free ranges around a circle determine the beacon (its height on the right side of
    // the robot's plane, as the guess is)
    for (e, b) in estimate.iter().zip(beacon) {
        assert!((e - b).abs() < 1e-6, "{estimate:?}");
    }
}

#[test]
fn a_numeric_sensor_linearizes_as_the_automatic_derivatives_of_the_same_model() {
    let numeric = NumericSensor::new(
        SPEC.clone(),
        Arc::new(|r: &Evaluation<'_, f64>| {
            let b = r.parameters.vector3("beacon");
            Some(vec![(b - r.state.position).norm() - r.z[0]])
        }),
    );
    let mut rng = SampleRng::new(5);
    for _ in 0..10 {
        let (times, poses) = random_poses(&mut rng, 1);
        let values = random_values(&RangeToBeacon, &poses[0], &mut rng);
        let z = [2.0];
        let (automatic, variables) = factor_for(&RangeToBeacon, &z, &times, &poses, &values);
        let (numeric, _) = factor_for(&numeric, &z, &times, &poses, &values);
        let refs: Vec<&Variable> = variables.iter().collect();
        let (a, n) = (automatic.linearize(&refs), numeric.linearize(&refs));
        assert!((&a.residual - &n.residual).amax() < 1e-14);
        for (ja, jn) in a.jacobians.iter().zip(&n.jacobians) {
            let (ja, jn) = (ja.as_ref().unwrap(), jn.as_ref().unwrap());
            // central differences: O(h²) truncation, O(ε/h) rounding, h ~ 1e-6 (1 + |x|)
            assert!((ja - jn).amax() < 1e-7 * (1.0 + ja.amax()), "{ja} vs {jn}");
        }
    }
    assert!(registry::find("RANGE_TO_BEACON").is_none(), "defined here, not in the core's list");
    assert_eq!(SensorKind::spec(&numeric).name, "RANGE_TO_BEACON");
}
