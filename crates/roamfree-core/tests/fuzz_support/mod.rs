//! What the `fuzz_*` property tests share: a robot problem, random calls of the façade's entry
//! points (good arguments and the edges of the float line mixed), a snapshot of everything the
//! problem holds, and the invariants every call must keep.
//!
//! The invariants, after any sequence of calls:
//!
//! * no call panics (proptest reports a panic as a failure);
//! * a call that returns `Err` leaves the problem exactly as it was ([`State`]: sensors and
//!   their counts, every variable's value and fixed flag, every factor and whether it is
//!   enabled, the pose timeline, the waiting readings, the parameter names, the window);
//! * every sensor's `attached + waiting + rejected` is the number of its readings that returned
//!   an outcome;
//! * every variable is finite and every pose's quaternion a unit one; what `estimate` and
//!   `predict_pose` return is finite.
//!
//! The budget is `PROPTEST_CASES` cases (each a sequence of calls); CI runs the default given
//! by each test, `make fuzz` many more.

#![allow(dead_code)]

use nalgebra::DMatrix;
use proptest::prelude::*;
use roamfree_core::graph::{Outcome, SensorCounts};
use roamfree_core::manifold::Domain;
use roamfree_core::params::{ProcessModel, TimeDependency};
use roamfree_core::solve::{SolverMethod, SolverOptions};
use roamfree_core::{Error, FusionProblem, ProblemConfig};

/// The sensors of the robot, with their reading sizes and covariance sizes.
pub const SENSORS: [(&str, &str, usize, usize); 5] = [
    ("odo", "DIFF_DRIVE_KINEMATIC", 2, 2),
    ("gps", "ABSOLUTE_POSITION", 3, 3),
    ("gyro", "ANGULAR_VELOCITY", 3, 3),
    ("mocap", "ABSOLUTE_POSE", 7, 6),
    ("vo", "DISPLACEMENT", 7, 6),
];

/// The parameter names a sequence touches: the sensors' own, placements and two free ones.
pub const PARAMETERS: [&str; 10] = [
    "odo_r",
    "odo_L",
    "gps_displacement",
    "gps_misalignment",
    "gyro_bias",
    "gyro_gain",
    "mocap_displacement",
    "vo_misalignment",
    "extra_a",
    "extra_b",
];

pub fn cases(default: u32) -> ProptestConfig {
    let cases = std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(default);
    ProptestConfig { cases, failure_persistence: None, ..ProptestConfig::default() }
}

/// A problem with the five sensors; r and L free or fixed; batch or a window.
pub fn robot(window: Option<f64>, free_rl: bool, method: SolverMethod) -> FusionProblem {
    let config = ProblemConfig {
        fixed_lag_length: window,
        keep_history: window.is_none(),
        solver: SolverOptions { method, ..SolverOptions::default() },
        ..ProblemConfig::default()
    };
    let mut p = FusionProblem::new(config).unwrap();
    p.add_sensor("odo", "DIFF_DRIVE_KINEMATIC", true).unwrap();
    p.add_parameter("odo_r", Domain::Euclidean(1), &[0.15], !free_rl).unwrap();
    p.add_parameter("odo_L", Domain::Euclidean(1), &[0.5], !free_rl).unwrap();
    for (name, kind, _, _) in &SENSORS[1..] {
        p.add_sensor(name, kind, false).unwrap();
    }
    p
}

// --- numbers ----------------------------------------------------------------------------------

/// Mostly ordinary numbers, sometimes the edges of the float line.
pub fn number() -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => -10.0..10.0f64,
        1 => prop::sample::select(vec![
            0.0, -0.0, 1e-300, -1e-300, 1e300, -1e300, f64::NAN, f64::INFINITY, f64::NEG_INFINITY,
            f64::MIN_POSITIVE, 5e-324, f64::MAX, 1e12, -1e12,
        ]),
    ]
}

/// Vectors of `n` numbers, sometimes of another length.
pub fn vector(n: usize) -> impl Strategy<Value = Vec<f64>> {
    prop_oneof![
        6 => prop::collection::vec(number(), n),
        1 => prop::collection::vec(number(), 0..n + 3),
    ]
}

/// A unit quaternion (w x y z) from four numbers, or the numbers as they are (often not unit).
pub fn maybe_unit(v: Vec<f64>, normalize: bool) -> Vec<f64> {
    let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
    if normalize && norm.is_finite() && norm > 1e-6 {
        v.iter().map(|x| x / norm).collect()
    } else {
        v
    }
}

/// Covariances of size `n`: diagonal with positive variances mostly, else anything.
pub fn covariance(n: usize) -> impl Strategy<Value = DMatrix<f64>> {
    prop_oneof![
        6 => prop::collection::vec(1e-8..1.0f64, n).prop_map(|d| DMatrix::from_diagonal(&nalgebra::DVector::from_vec(d))),
        1 => prop::collection::vec(number(), n * n).prop_map(move |v| DMatrix::from_vec(n, n, v)),
        1 => (0..n + 2).prop_map(|k| DMatrix::identity(k, k) * 1e-2),
    ]
}

pub fn domain() -> impl Strategy<Value = Domain> {
    prop::sample::select(vec![
        Domain::Euclidean(1),
        Domain::Euclidean(3),
        Domain::Euclidean(2),
        Domain::Euclidean(9),
        Domain::SO3,
        Domain::SE3,
    ])
}

/// A value of `domain`'s size (a unit quaternion where one belongs, usually), or not.
pub fn value_for(domain: Domain) -> impl Strategy<Value = Vec<f64>> {
    let n = domain.ambient_dim();
    (vector(n), any::<bool>()).prop_map(move |(v, normalize)| {
        if v.len() < 4 {
            return v;
        }
        match domain {
            Domain::SO3 => maybe_unit(v, normalize),
            Domain::SE3 if v.len() == 7 => {
                let mut x = v[..3].to_vec();
                x.extend(maybe_unit(v[3..].to_vec(), normalize));
                x
            }
            _ => v,
        }
    })
}

pub fn time_dependency() -> impl Strategy<Value = TimeDependency> {
    let rate = prop_oneof![3 => prop::sample::select(vec![0.1, 1.0, 2.0]), 1 => number()];
    let a = prop_oneof![
        3 => 1usize..5,
        1 => prop::sample::select(vec![0usize, 17, 100_000, 1_000_000_000, 1 << 62, 1 << 63, usize::MAX]),
    ];
    prop_oneof![
        (rate.clone(), a).prop_map(|(bandwidth, a)| TimeDependency::LimitedBandwidth { bandwidth, a }),
        rate.prop_map(|spacing| TimeDependency::LinearInterpolation { spacing }),
    ]
}

// --- calls ------------------------------------------------------------------------------------

/// One call of a public entry point of the façade.
#[derive(Clone, Debug)]
pub enum Call {
    /// `repeat` master readings, each `dt` after the previous one.
    Master {
        dt: f64,
        z: Vec<f64>,
        cov: DMatrix<f64>,
        repeat: usize,
    },
    /// A reading of a non-master sensor `offset` s after the newest pose.
    Reading {
        sensor: usize,
        offset: f64,
        z: Vec<f64>,
        normalize: bool,
        cov: DMatrix<f64>,
    },
    Control {
        offset: f64,
        u: Vec<f64>,
    },
    Estimate {
        iterations: usize,
    },
    Predict {
        offset: f64,
    },
    AddParameter {
        name: usize,
        domain: Domain,
        value: Vec<f64>,
        fixed: bool,
    },
    AddTimeVarying {
        name: usize,
        domain: Domain,
        value: Vec<f64>,
        time: TimeDependency,
        random_walk: bool,
    },
    Share {
        from: usize,
        to: usize,
    },
    SetParameter {
        name: usize,
        value: Vec<f64>,
    },
    Fix {
        name: usize,
        fixed: bool,
    },
    Displacement {
        sensor: usize,
        value: Vec<f64>,
    },
    Misalignment {
        sensor: usize,
        value: Vec<f64>,
    },
    SharePlacement {
        sensor: usize,
        from: usize,
    },
    Gate {
        sensor: usize,
        chi2: Option<f64>,
    },
    Enable {
        sensor: usize,
        enabled: bool,
    },
    ConstraintStd {
        std: Vec<f64>,
    },
    ParameterPrior {
        name: usize,
        value: Vec<f64>,
        variance: f64,
        t: Option<f64>,
    },
    PosePrior {
        t: f64,
        variance: f64,
    },
    Covariance {
        name: usize,
    },
}

pub fn call() -> impl Strategy<Value = Call> {
    let sensor = 0..SENSORS.len();
    let name = 0..PARAMETERS.len();
    let dt = prop_oneof![6 => prop::sample::select(vec![0.02, 0.05, 0.1, 0.25]), 1 => number()];
    prop_oneof![
        8 => (dt, vector(2), covariance(2), 1usize..20).prop_map(|(dt, z, cov, repeat)| Call::Master { dt, z, cov, repeat }),
        6 => (sensor.clone(), -3.0..1.0f64, any::<bool>(), any::<bool>(), any::<u8>()).prop_flat_map(|(s, offset, far, normalize, _)| {
            let (_, _, n, m) = SENSORS[s];
            let offset = if far { prop_oneof![Just(1e12), Just(-1e12), number()].boxed() } else { Just(offset).boxed() };
            (Just(s), offset, vector(n), Just(normalize), covariance(m))
                .prop_map(|(sensor, offset, z, normalize, cov)| Call::Reading { sensor, offset, z, normalize, cov })
        }),
        1 => (number(), vector(2)).prop_map(|(offset, u)| Call::Control { offset, u }),
        3 => prop_oneof![4 => 1usize..8, 1 => Just(0usize), 1 => Just(usize::MAX)].prop_map(|iterations| Call::Estimate { iterations }),
        1 => number().prop_map(|offset| Call::Predict { offset }),
        2 => (name.clone(), domain(), any::<bool>()).prop_flat_map(|(n, d, fixed)| {
            value_for(d).prop_map(move |value| Call::AddParameter { name: n, domain: d, value, fixed })
        }),
        2 => (name.clone(), domain(), time_dependency(), any::<bool>()).prop_flat_map(|(n, d, time, random_walk)| {
            value_for(d).prop_map(move |value| Call::AddTimeVarying { name: n, domain: d, value, time, random_walk })
        }),
        2 => (name.clone(), name.clone()).prop_map(|(from, to)| Call::Share { from, to }),
        1 => (name.clone(), prop_oneof![value_for(Domain::Euclidean(1)), value_for(Domain::Euclidean(3)), value_for(Domain::SO3)])
            .prop_map(|(name, value)| Call::SetParameter { name, value }),
        1 => (name.clone(), any::<bool>()).prop_map(|(name, fixed)| Call::Fix { name, fixed }),
        1 => (sensor.clone(), vector(3)).prop_map(|(sensor, value)| Call::Displacement { sensor, value }),
        1 => (sensor.clone(), value_for(Domain::SO3)).prop_map(|(sensor, value)| Call::Misalignment { sensor, value }),
        1 => (sensor.clone(), sensor.clone()).prop_map(|(sensor, from)| Call::SharePlacement { sensor, from }),
        1 => (sensor.clone(), prop::option::of(number())).prop_map(|(sensor, chi2)| Call::Gate { sensor, chi2 }),
        1 => (sensor.clone(), any::<bool>()).prop_map(|(sensor, enabled)| Call::Enable { sensor, enabled }),
        1 => vector(4).prop_map(|std| Call::ConstraintStd { std }),
        1 => (name.clone(), vector(3), number(), prop::option::of(number()))
            .prop_map(|(name, value, variance, t)| Call::ParameterPrior { name, value, variance, t }),
        1 => (number(), number()).prop_map(|(t, variance)| Call::PosePrior { t, variance }),
        1 => name.prop_map(|name| Call::Covariance { name }),
    ]
}

// --- state ------------------------------------------------------------------------------------

/// Everything a problem holds that a call could change.
#[derive(Clone, Debug, PartialEq)]
pub struct State {
    pub counts: Vec<(String, SensorCounts)>,
    pub variables: Vec<(usize, Vec<f64>, bool)>,
    pub factors: Vec<(usize, bool)>,
    pub timeline: Vec<f64>,
    pub pending: usize,
    pub parameters: Vec<String>,
    pub window: (f64, usize),
}

impl State {
    pub fn of(p: &FusionProblem) -> Self {
        let g = p.graph();
        Self {
            counts: p.sensor_names().into_iter().map(|s| (s.clone(), p.counts(&s).unwrap().clone())).collect(),
            variables: g.factors().variables.iter().map(|(&id, v)| (id, v.value.clone(), v.fixed)).collect(),
            factors: g.factors().factors.iter().map(|(&id, f)| (id, f.enabled)).collect(),
            timeline: g.timeline().iter().map(|n| n.0).collect(),
            pending: g.pending_count(),
            parameters: p.parameter_names(),
            window: (g.window_start(), g.marginalizations()),
        }
    }
}

/// The fuzzer's model: how many readings of each sensor returned an outcome.
#[derive(Default)]
pub struct Model {
    pub accepted: std::collections::BTreeMap<String, usize>,
}

/// Make `call` on `p`; returns whether it returned `Ok`. Checks the invariants of the module
/// documentation that concern this call (an `Err` changed nothing; returned poses are finite).
pub fn apply(p: &mut FusionProblem, model: &mut Model, call: &Call) -> bool {
    let before = State::of(p);
    let newest = p.graph().newest().0;
    let sensor_name = |s: usize| SENSORS[s].0;
    let parameter = |n: usize| PARAMETERS[n];
    let ok = match call {
        Call::Master { dt, z, cov, repeat } => {
            let mut t = newest;
            let mut all_ok = true;
            for _ in 0..*repeat {
                t += dt;
                let before = State::of(p);
                match p.add_measurement("odo", t, z, cov) {
                    Ok(outcome) => count(model, "odo", &outcome),
                    Err(e) => {
                        assert_unchanged(&before, p, &e);
                        all_ok = false;
                    }
                }
            }
            check_whole(p);
            return all_ok;
        }
        Call::Reading { sensor, offset, z, normalize, cov } => {
            let mut z = z.clone();
            if z.len() == 7 {
                let q = maybe_unit(z[3..].to_vec(), *normalize);
                z[3..].copy_from_slice(&q);
            }
            let name = sensor_name(*sensor);
            p.add_measurement(name, newest + offset, &z, cov).map(|outcome| count(model, name, &outcome))
        }
        Call::Control { offset, u } => p.add_control("odo", newest + offset, u).map(drop),
        Call::Estimate { iterations } => {
            let constants = constant_values(p);
            match p.estimate(*iterations) {
                Ok(pose) => {
                    assert!(pose.iter().all(|v| v.is_finite()), "estimate returned {pose:?}");
                    Ok(())
                }
                Err(Error::Solve(_) | Error::NotDetermined { .. }) => {
                    // a failed solve writes nothing back (the window's slide and the attachment
                    // of waiting readings at its start stand: they are the estimate cycle's)
                    assert_eq!(constants, constant_values(p), "a failed estimate changed a parameter");
                    check_whole(p);
                    return false;
                }
                Err(e) => Err(e),
            }
        }
        Call::Predict { offset } => p.predict_pose(newest + offset).map(|x| {
            assert!(x.iter().all(|v| v.is_finite()), "predict_pose({}) returned {x:?}", newest + offset);
        }),
        Call::AddParameter { name, domain, value, fixed } => p.add_parameter(parameter(*name), *domain, value, *fixed),
        Call::AddTimeVarying { name, domain, value, time, random_walk } => {
            let process = if *random_walk {
                let n = domain.tangent_dim();
                ProcessModel::RandomWalk { q: DMatrix::identity(n, n) * 1e-4 }
            } else {
                ProcessModel::None
            };
            p.add_time_varying_parameter(parameter(*name), *domain, value, false, *time, process)
        }
        Call::Share { from, to } => p.share_parameter(parameter(*from), parameter(*to)),
        Call::SetParameter { name, value } => p.set_parameter(parameter(*name), value),
        Call::Fix { name, fixed } => p.set_parameter_fixed(parameter(*name), *fixed),
        Call::Displacement { sensor, value } => p.set_sensor_displacement(sensor_name(*sensor), value, false),
        Call::Misalignment { sensor, value } => p.set_sensor_misalignment(sensor_name(*sensor), value, false),
        Call::SharePlacement { sensor, from } => p.share_geometric_parameters(sensor_name(*sensor), sensor_name(*from)),
        Call::Gate { sensor, chi2 } => p.set_gate(sensor_name(*sensor), *chi2),
        Call::Enable { sensor, enabled } => p.set_sensor_enabled(sensor_name(*sensor), *enabled),
        Call::ConstraintStd { std } => p.set_constraint_std("odo", std),
        Call::ParameterPrior { name, value, variance, t } => {
            let n = p.parameter_domain(parameter(*name)).map(|d| d.tangent_dim()).unwrap_or(3);
            p.add_parameter_prior(parameter(*name), value, &(DMatrix::identity(n, n) * *variance), *t)
        }
        Call::PosePrior { t, variance } => {
            p.add_pose_prior(*t, &Domain::SE3.identity(), &(DMatrix::identity(6, 6) * *variance)).map(drop)
        }
        Call::Covariance { name } => match p.parameter_covariance(parameter(*name)) {
            Ok(c) => {
                assert!(c.iter().all(|v| v.is_finite()), "covariance of {} is {c}", parameter(*name));
                Ok(())
            }
            Err(Error::CovarianceUnavailable { .. }) => {
                check_whole(p);
                return false;
            }
            Err(e) => Err(e),
        },
    };
    let ok = match ok {
        Ok(()) => true,
        Err(e) => {
            assert_unchanged(&before, p, &e);
            false
        }
    };
    check_whole(p);
    ok
}

fn count(model: &mut Model, sensor: &str, _outcome: &Outcome) {
    *model.accepted.entry(sensor.to_string()).or_default() += 1;
}

fn constant_values(p: &FusionProblem) -> Vec<(String, Vec<f64>)> {
    p.parameter_names()
        .into_iter()
        .filter(|n| !p.is_time_varying(n).unwrap())
        .map(|n| {
            let v = p.get_parameter(&n).unwrap();
            (n, v)
        })
        .collect()
}

fn assert_unchanged(before: &State, p: &FusionProblem, error: &Error) {
    let after = State::of(p);
    assert!(before == &after, "a call that failed with \"{error}\" changed the problem:\n{before:?}\n{after:?}");
    assert!(!error.to_string().is_empty());
}

/// The invariants that hold between calls: finite variables, unit quaternions, placements of
/// their domains.
pub fn check_whole(p: &FusionProblem) {
    for (id, v) in &p.graph().factors().variables {
        assert!(v.value.iter().all(|x| x.is_finite()), "variable {id} ({:?}) is {:?}", v.domain, v.value);
        let q = match v.domain {
            Domain::SO3 => Some(&v.value[..]),
            Domain::SE3 => Some(&v.value[3..]),
            _ => None,
        };
        if let Some(q) = q {
            let norm = q.iter().map(|x| x * x).sum::<f64>().sqrt();
            assert!((norm - 1.0).abs() < 1e-9, "variable {id}: quaternion of norm {norm}");
        }
    }
    for (name, ..) in SENSORS {
        let s = p.graph().sensors().get(p.graph().sensors().id(name).unwrap());
        assert_eq!(p.parameter_domain(s.displacement()).unwrap(), Domain::Euclidean(3), "{name} displacement");
        assert_eq!(p.parameter_domain(s.misalignment()).unwrap(), Domain::SO3, "{name} misalignment");
    }
}

/// Counts add up: `attached + waiting + rejected` is the number of readings with an outcome.
pub fn check_counts(p: &FusionProblem, model: &Model) {
    for name in p.sensor_names() {
        let c = p.counts(&name).unwrap();
        let accepted = model.accepted.get(&name).copied().unwrap_or(0);
        assert_eq!(c.attached + c.waiting + c.rejected_total(), accepted, "sensor {name}: {c:?}");
    }
}
