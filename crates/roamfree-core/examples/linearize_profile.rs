//! Where one factor's linearization time goes, single-threaded, for the hot edge kinds of the
//! demo chain and the LURCH run: the error through the generic function (`evaluate::<f64>`),
//! the whitened residual (through the hand-written path where there is one), the hand-written
//! linearization (`linearize_into`, through `SensorModel::error_jacobian`) and the automatic one
//! (`autodiff_into`, one `Dual64` pass per free tangent coordinate), timed alternately in the
//! same run. The placement is fixed and the poses and calibration parameters free, as in the
//! demo.
//!
//! `cargo run --release -p roamfree-core --example linearize_profile`

use std::hint::black_box;
use std::time::Instant;

use roamfree_core::manifold::Domain;
use roamfree_core::sensors::absolute_position::AbsolutePosition;
use roamfree_core::sensors::diff_drive::DiffDrive;
use roamfree_core::sensors::fixed_feature_position::FixedFeaturePosition;
use roamfree_core::sensors::generic_odometer::GenericOdometer;
use roamfree_core::sensors::{EdgeLayout, PoseInputs, SensorEdge, SensorModel, Slot};
use roamfree_core::sensors::{DISPLACEMENT_DOMAIN, MISALIGNMENT_DOMAIN};
use roamfree_core::solve::{AutoDiffFactor, Factor, Variable, Whitener};
use roamfree_core::testing::sensors::{random_poses, random_reading, random_values};
use roamfree_core::testing::SampleRng;

const CALLS: usize = 20_000;
const ROUNDS: usize = 9;

/// Mean time of `CALLS` calls of `f`, in µs.
fn round_us(f: &mut dyn FnMut()) -> f64 {
    let start = Instant::now();
    for _ in 0..CALLS {
        f();
    }
    start.elapsed().as_secs_f64() * 1e6 / CALLS as f64
}

fn profile<M: SensorModel + Clone>(model: M, hand_only: bool) {
    let spec = model.spec().clone();
    let mut rng = SampleRng::new(7);
    let (times, poses) = random_poses(&mut rng, spec.order.pose_count());
    let z = random_reading(&model, spec.reading_dims[0], &mut rng);
    let values = random_values(&model, poses.last().unwrap(), &mut rng);
    let mut domains = vec![DISPLACEMENT_DOMAIN, MISALIGNMENT_DOMAIN];
    domains.extend(spec.parameters.iter().map(|p| p.domain));
    let slots = domains.iter().map(|&domain| Slot { domain, weights: vec![1.0] }).collect();
    let layout = EdgeLayout { poses: PoseInputs::Nodes(times), slots };
    let n_poses = poses.len();
    let mut variables: Vec<Variable> = poses.into_iter().map(|p| Variable::new(Domain::SE3, p, false)).collect();
    variables.extend(domains.iter().zip(values).map(|(&d, v)| Variable::new(d, v, false)));
    variables[n_poses].fixed = true;
    variables[n_poses + 1].fixed = true;
    let n = spec.error_dim(z.len());
    let whitener = Whitener::from_covariance(&rng.spd_matrix(n, 0.1), n).unwrap();
    let factor = AutoDiffFactor::new(SensorEdge { model, z, layout }, (0..variables.len()).collect(), whitener);
    let refs: Vec<&Variable> = variables.iter().collect();
    let mut columns = Vec::new();
    let mut m = 0;
    for v in &refs {
        columns.push((!v.fixed).then_some(m));
        m += if v.fixed { 0 } else { v.domain.tangent_dim() };
    }
    let (mut residual, mut jacobian) = (vec![0.0; n], vec![0.0; n * m]);
    let mut best = [f64::INFINITY; 4];
    for _ in 0..ROUNDS {
        if hand_only {
            best[1] = best[1].min(round_us(&mut || {
                jacobian.fill(0.0);
                factor.linearize_into(black_box(&refs), &columns, &mut residual, &mut jacobian);
                black_box(&jacobian);
            }));
            continue;
        }
        best[0] = best[0].min(round_us(&mut || drop(black_box(factor.residual(black_box(&refs))))));
        best[3] = best[3].min(round_us(&mut || drop(black_box(factor.error(black_box(&refs))))));
        best[1] = best[1].min(round_us(&mut || {
            jacobian.fill(0.0);
            factor.linearize_into(black_box(&refs), &columns, &mut residual, &mut jacobian);
            black_box(&jacobian);
        }));
        if hand_only {
            continue;
        }
        best[2] = best[2].min(round_us(&mut || {
            jacobian.fill(0.0);
            factor.autodiff_into(black_box(&refs), &columns, &mut residual, &mut jacobian);
            black_box(&jacobian);
        }));
    }
    let [res, hand, auto, generic] = best;
    println!("| {} | {m} | {generic:.3} | {res:.3} | {hand:.3} | {auto:.3} | {:.2} |", spec.name, hand / auto);
}

fn main() {
    println!("fastest of {ROUNDS} rounds of {CALLS} calls, µs per call");
    println!();
    println!(
        "| sensor | free columns | error, generic `f64` | whitened residual | hand-written linearization \
         | automatic linearization | hand / automatic |"
    );
    println!("|---|---|---|---|---|---|---|");
    // `--hand-only`: time the hand-written path alone (for a profiler)
    let hand_only = std::env::args().any(|a| a == "--hand-only");
    profile(DiffDrive, hand_only);
    profile(GenericOdometer, hand_only);
    profile(AbsolutePosition, hand_only);
    profile(FixedFeaturePosition, hand_only);
}
