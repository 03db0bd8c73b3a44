//! The sensor models against ground truth computed independently in this file (closed-form
//! arc geometry, rigid-body kinematics written out with nalgebra's `UnitQuaternion`, the
//! paper's equation 3 inverted by hand, its equation 2, spherical coordinates, the scan
//! plane's cut through a vertical landmark): a reading simulated from a known pose, twist and
//! placement (lever arm S, misalignment q_OS) must give zero error, and a perturbed reading
//! must give exactly the perturbation with the documented sign (e = ẑ − z) — for quaternions
//! in a reading, perturbed on the right, z_q ⊗ exp(δ) gives −δ.
//!
//! The order-1 predictor is the exact constant-twist rule: on a circular arc it recovers the
//! true speed, no lateral speed and the true turn rate (a chord-over-dt rule would read the
//! speed low by v·φ²/6, φ = ω dt/2; the arc test would catch it).

mod common;

use std::f64::consts::PI;

use common::{pose, position, unit};
use nalgebra::{UnitQuaternion, Vector3};
use roamfree_core::manifold::{Domain, Scalar};
use roamfree_core::sensors::frame::{integrate_twist, robot_twist_from_sensor, twist_between};
use roamfree_core::sensors::{predict_sensor_state, registry, Order, SensorKindRef};
use roamfree_core::testing::sensors::error;
use roamfree_core::testing::{random_point, SampleRng};

fn kind(name: &str) -> SensorKindRef {
    registry::find(name).unwrap()
}

const EXACT: f64 = 1e-12;

fn vector(v: &[f64]) -> Vector3<f64> {
    Vector3::new(v[0], v[1], v[2])
}

fn assert_close(got: &Vector3<f64>, want: &Vector3<f64>, tol: f64, what: &str) {
    assert!((got - want).norm() <= tol * want.norm().max(1.0), "{what}: got {got:?}, want {want:?}");
}

// --- order 1 on a circular arc -----------------------------------------------------------

/// Pose at time t on a circle driven at speed v and turn rate ω, starting at the origin with
/// heading ψ0, then tilted and shifted rigidly (the body twist does not depend on where the
/// plane of motion is).
fn arc_pose(v: f64, w: f64, psi0: f64, t: f64, tilt: &UnitQuaternion<f64>, shift: &Vector3<f64>) -> Vec<f64> {
    let radius = v / w;
    let psi = psi0 + w * t;
    let planar = Vector3::new(radius * (psi.sin() - psi0.sin()), -radius * (psi.cos() - psi0.cos()), 0.0);
    let heading = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), psi);
    pose(&(tilt * planar + shift), &(tilt * heading))
}

#[test]
fn twist_between_on_a_circular_arc_is_the_turn_rate_and_the_true_speed() {
    let tilt = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0);
    let shift = Vector3::new(4.0, -2.0, 1.5);
    for (v, w, dt, psi0) in [(1.0, 0.5, 0.05, 0.0), (0.7, -1.3, 0.1, 2.0), (2.0, 3.0, 0.02, -1.0), (0.3, 2.5, 0.5, 0.4)]
    {
        for (frame, shift) in [(UnitQuaternion::identity(), Vector3::zeros()), (tilt, shift)] {
            let x0 = arc_pose(v, w, psi0, 0.0, &frame, &shift);
            let x1 = arc_pose(v, w, psi0, dt, &frame, &shift);
            let (got_v, got_w) = twist_between(&x0, &x1, dt);
            assert_close(&got_w, &Vector3::new(0.0, 0.0, w), EXACT, "turn rate");
            assert_close(&got_v, &Vector3::new(v, 0.0, 0.0), EXACT, "speed");
        }
    }
}

#[test]
fn predicted_state_on_an_arc_places_the_sensor_by_its_lever_arm_and_misalignment() {
    let (v, w, dt) = (1.2, 0.8, 0.05);
    let x0 = arc_pose(v, w, 0.3, 0.0, &UnitQuaternion::identity(), &Vector3::zeros());
    let x1 = arc_pose(v, w, 0.3, dt, &UnitQuaternion::identity(), &Vector3::zeros());
    let lever_arm = Vector3::new(0.4, -0.1, 0.3);
    let q_os = UnitQuaternion::from_euler_angles(0.1, 0.5, -0.7);
    let state = predict_sensor_state(&[&x0, &x1], &[10.0, 10.0 + dt], lever_arm.as_slice(), &common::wxyz(&q_os));
    let body_v = Vector3::new(v, 0.0, 0.0);
    let body_w = Vector3::new(0.0, 0.0, w);
    // a point of a rigid body moves at v + ω × S; the sensor reads it in its own axes
    assert_close(&state.velocity, &(q_os.inverse() * (body_v + body_w.cross(&lever_arm))), EXACT, "velocity");
    assert_close(&state.angular_velocity, &(q_os.inverse() * body_w), EXACT, "angular velocity");
    assert_close(&state.position, &(position(&x1) + unit(&x1[3..]) * lever_arm), EXACT, "position");
    let orientation = unit(&x1[3..]) * q_os;
    let got = UnitQuaternion::from_quaternion(state.orientation);
    assert!(got.angle_to(&orientation) < EXACT);
    assert_eq!(state.acceleration, Vector3::zeros());
    assert_eq!(state.angular_acceleration, Vector3::zeros());
}

// --- integrate_twist and twist_between ----------------------------------------------------

/// Constant body twist for dt, by quadrature: q₁ = q₀ exp(ω dt) and p₁ = p₀ + ∫₀^dt R₀ exp(ω s) v ds
/// (composite Simpson, 2000 panels: error far below 1e-13 for these steps), with nalgebra's
/// own exponential, independent of the core's closed form.
fn constant_twist_step(x0: &[f64], v: &Vector3<f64>, w: &Vector3<f64>, dt: f64) -> Vec<f64> {
    let q0 = unit(&x0[3..]);
    let panels = 2000;
    let h = dt / panels as f64;
    let f = |s: f64| q0 * (UnitQuaternion::from_scaled_axis(w * s) * v);
    let mut travel = f(0.0) + f(dt);
    for k in 1..panels {
        travel += f(k as f64 * h) * if k % 2 == 1 { 4.0 } else { 2.0 };
    }
    let p1 = position(x0) + travel * (h / 3.0);
    pose(&p1, &(q0 * UnitQuaternion::from_scaled_axis(w * dt)))
}

#[test]
fn integrate_twist_is_the_constant_twist_motion_and_twist_between_inverts_it() {
    let mut rng = SampleRng::new(1);
    for _ in 0..50 {
        let x0 = random_point(Domain::SE3, &mut rng);
        let v = vector(&rng.normal_vector(3, 1.5));
        let dt = rng.range(0.02, 0.1);
        let w = vector(&rng.rotation_vector(0.0, PI - 0.01)) / dt; // |ω dt| < π
        let x1 = integrate_twist(&x0, &v, &w, dt);
        assert!(common::pose_difference(&x1, &constant_twist_step(&x0, &v, &w, dt)) < EXACT, "{x1:?}");
        let (got_v, got_w) = twist_between(&x0, &x1, dt);
        assert_close(&got_v, &v, 1e-10, "v");
        assert_close(&got_w, &w, 1e-10, "ω");
        // and the other way round: any two poses are joined by the twist between them
        let y = random_point(Domain::SE3, &mut rng);
        let (tv, tw) = twist_between(&x0, &y, dt);
        assert!(common::pose_difference(&integrate_twist(&x0, &tv, &tw, dt), &y) < 1e-10);
    }
    // straight motion (ω = 0) goes through the series branches
    let x0 = random_point(Domain::SE3, &mut rng);
    let x1 = integrate_twist(&x0, &Vector3::new(1.0, 0.0, 0.0), &Vector3::zeros(), 0.1);
    let (v, w) = twist_between(&x0, &x1, 0.1);
    assert_close(&v, &Vector3::new(1.0, 0.0, 0.0), EXACT, "v");
    assert_close(&w, &Vector3::zeros(), EXACT, "ω");
}

#[test]
fn robot_twist_from_sensor_inverts_the_rigid_body_transport() {
    let mut rng = SampleRng::new(2);
    for _ in 0..20 {
        let (v_o, w_o) = (vector(&rng.normal_vector(3, 1.0)), vector(&rng.normal_vector(3, 1.0)));
        let s = rng.normal_vector(3, 0.5);
        let q_os = rng.unit_quaternion();
        let r_os = unit(&q_os);
        let v_s = r_os.inverse() * (v_o + w_o.cross(&vector(&s)));
        let w_s = r_os.inverse() * w_o;
        let (got_v, got_w) = robot_twist_from_sensor(&v_s, &w_s, &s, &q_os);
        assert_close(&got_v, &v_o, EXACT, "v_O");
        assert_close(&got_w, &w_o, EXACT, "ω_O");
    }
}

// --- every sensor type: a hand-simulated reading gives zero error -------------------------

/// A known robot motion and sensor placement: one, two or three poses (oldest first), the
/// last of which is "the" pose of order-0 and order-1 readings and the middle one of order 2.
struct Scene {
    times: Vec<f64>,
    poses: Vec<Vec<f64>>,
    /// Robot-frame body twist at the reference pose (constant over the interval for order 1).
    v: Vector3<f64>,
    w: Vector3<f64>,
    lever_arm: Vector3<f64>,
    q_os: UnitQuaternion<f64>,
}

impl Scene {
    /// Two poses joined by the constant body twist (v, ω).
    fn new(seed: u64, v: Vector3<f64>, w: Vector3<f64>) -> Self {
        let mut rng = SampleRng::new(seed);
        let x0 = random_point(Domain::SE3, &mut rng);
        let dt = rng.range(0.02, 0.1);
        let t0 = rng.range(0.0, 50.0);
        let x1 = constant_twist_step(&x0, &v, &w, dt);
        let lever_arm = vector(&rng.normal_vector(3, 0.4));
        let q_os = unit(&rng.unit_quaternion());
        Scene { times: vec![t0, t0 + dt], poses: vec![x0, x1], v, w, lever_arm, q_os }
    }

    /// Three evenly spaced poses of [`ConstantAcceleration::example`] around t = 0.8 s, where
    /// central differences are exact; `v`, `w` are the body twist at the middle pose.
    fn accelerating(seed: u64) -> Self {
        let mut rng = SampleRng::new(seed);
        let m = ConstantAcceleration::example();
        let (t1, dt) = (0.8, rng.range(0.02, 0.1));
        let times = vec![t1 - dt, t1, t1 + dt];
        let poses = times.iter().map(|&t| m.pose(t)).collect();
        let r1 = m.rotation(t1);
        let v = r1.inverse() * (m.v0 + m.a * t1);
        let w = m.axis * (m.w0 + m.alpha * t1);
        let lever_arm = vector(&rng.normal_vector(3, 0.4));
        let q_os = unit(&rng.unit_quaternion());
        Scene { times, poses, v, w, lever_arm, q_os }
    }

    /// The error of `sensor_type` for reading `z` and parameters `params` in this scene.
    fn error(&self, sensor_type: &str, z: &[f64], params: &[Vec<f64>]) -> Vec<f64> {
        let n = self.poses.len();
        let kind = kind(sensor_type);
        let order = kind.spec().order;
        let (poses, pose_times) = match if order == Order::Relative { 1 } else { order.derivatives() } {
            0 => (self.poses[n - 1..].to_vec(), self.times[n - 1..].to_vec()),
            1 => (self.poses[n - 2..].to_vec(), self.times[n - 2..].to_vec()),
            _ => (self.poses.clone(), self.times.clone()),
        };
        let mut values = vec![self.lever_arm.as_slice().to_vec(), common::wxyz(&self.q_os).to_vec()];
        values.extend(params.iter().cloned());
        error(kind.as_ref(), z, &pose_times, &poses, &values).as_slice().to_vec()
    }

    /// A scene in which the *sensor frame* moves with the twist `(v_s, ω_s)` in its own axes;
    /// the robot frame's twist follows from the placement: ω_O = R_OS ω_S, v_O = R_OS v_S − ω_O × S.
    fn with_sensor_twist(seed: u64, v_s: Vector3<f64>, w_s: Vector3<f64>) -> Self {
        let probe = Scene::new(seed, Vector3::zeros(), Vector3::zeros());
        let w_o = probe.q_os * w_s;
        let v_o = probe.q_os * v_s - w_o.cross(&probe.lever_arm);
        Scene::new(seed, v_o, w_o)
    }

    /// The reference pose: the last one, or the middle of three.
    fn reference(&self) -> &[f64] {
        &self.poses[if self.poses.len() == 3 { 1 } else { self.poses.len() - 1 }]
    }

    fn robot_orientation(&self) -> UnitQuaternion<f64> {
        unit(&self.reference()[3..])
    }

    fn sensor_orientation(&self) -> UnitQuaternion<f64> {
        self.robot_orientation() * self.q_os
    }

    fn sensor_position(&self) -> Vector3<f64> {
        position(self.reference()) + self.robot_orientation() * self.lever_arm
    }

    /// Where a world point F is, seen from the sensor.
    fn in_sensor_frame(&self, feature: &Vector3<f64>) -> Vector3<f64> {
        self.sensor_orientation().inverse() * (feature - self.sensor_position())
    }

    /// Where the sensor's x-y plane cuts the vertical line through F, in sensor axes: the line
    /// A + s d (A = its foot at world height 0, d = world up, both seen from the sensor) meets
    /// the plane z_S = 0 at s = −A_z / d_z.
    fn scan_plane_hit(&self, feature: &Vector3<f64>) -> Vector3<f64> {
        let foot = self.in_sensor_frame(&Vector3::new(feature.x, feature.y, 0.0));
        let up = self.sensor_orientation().inverse() * Vector3::z();
        let hit = foot - up * (foot.z / up.z);
        assert!(hit.z.abs() < 1e-12);
        hit
    }

    /// Velocity of the sensor's point, robot axes: a rigid body's point moves at v + ω × S.
    fn point_velocity(&self) -> Vector3<f64> {
        self.v + self.w.cross(&self.lever_arm)
    }
}

fn moving(seed: u64) -> Scene {
    Scene::new(seed, Vector3::new(1.0, 0.2, -0.1), Vector3::new(0.3, -0.2, 0.9))
}

fn quaternion_values(q: &UnitQuaternion<f64>) -> Vec<f64> {
    common::wxyz(q).to_vec()
}

/// Gain and bias values that are far from nominal, so a mix-up of the two would show.
fn gain_and_bias() -> (Vector3<f64>, Vector3<f64>) {
    (Vector3::new(1.05, 0.97, 1.1), Vector3::new(0.02, -0.03, 0.05))
}

/// Reading and parameters of `sensor_type` simulated by hand from a scene.
fn simulated_reading(sensor_type: &str, seed: u64) -> (Scene, Vec<f64>, Vec<Vec<f64>>) {
    let values = |v: &Vector3<f64>| v.as_slice().to_vec();
    match sensor_type {
        "ABSOLUTE_POSITION" => {
            let scene = moving(seed);
            let z = scene.sensor_position();
            (scene, values(&z), vec![])
        }
        "GENERIC_ODOMETER" => {
            let scene = moving(seed);
            let r_so = scene.q_os.inverse();
            let v_s = r_so * scene.point_velocity();
            let w_s = r_so * scene.w;
            (scene, vec![v_s.x, v_s.y, v_s.z, w_s.x, w_s.y, w_s.z], vec![])
        }
        "DIFF_DRIVE_KINEMATIC" => {
            // the sensor (kinematic centre) moves forward at v_x turning at ω_z in its own axes;
            // the robot frame's twist follows from the placement
            let (speed, turn, radius, baseline) = (0.8, 0.6, 0.15, 0.5);
            let probe = Scene::new(seed, Vector3::zeros(), Vector3::zeros());
            let w_o = probe.q_os * Vector3::new(0.0, 0.0, turn);
            let v_o = probe.q_os * Vector3::new(speed, 0.0, 0.0) - w_o.cross(&probe.lever_arm);
            let scene = Scene::new(seed, v_o, w_o);
            // equation 3 inverted: ω_l = (v − ω L/2)/r, ω_r = (v + ω L/2)/r
            let left = (speed - turn * baseline / 2.0) / radius;
            let right = (speed + turn * baseline / 2.0) / radius;
            (scene, vec![left, right], vec![vec![radius], vec![baseline]])
        }
        "FIXED_FEATURE_POSITION" => {
            let scene = moving(seed);
            let feature = Vector3::new(3.0, -1.0, 2.0);
            let z = scene.in_sensor_frame(&feature);
            (scene, values(&z), vec![values(&feature)])
        }
        "ABSOLUTE_POSE" => {
            let scene = moving(seed);
            let mut z = values(&scene.sensor_position());
            z.extend(quaternion_values(&scene.sensor_orientation()));
            (scene, z, vec![])
        }
        "ABSOLUTE_ORIENTATION" => {
            let scene = moving(seed);
            let z = quaternion_values(&scene.sensor_orientation());
            (scene, z, vec![])
        }
        "ABSOLUTE_VELOCITY" => {
            // world velocity of the antenna at the later pose of the interval
            let scene = moving(seed);
            let z = scene.robot_orientation() * scene.point_velocity();
            (scene, values(&z), vec![])
        }
        "LINEAR_VELOCITY" => {
            let scene = moving(seed);
            let (gain, bias) = gain_and_bias();
            let z = gain.component_mul(&(scene.q_os.inverse() * scene.point_velocity())) + bias;
            (scene, values(&z), vec![values(&gain), values(&bias)])
        }
        "ANGULAR_VELOCITY" => {
            let scene = moving(seed);
            let (gain, bias) = gain_and_bias();
            let z = gain.component_mul(&(scene.q_os.inverse() * scene.w)) + bias;
            (scene, values(&z), vec![values(&gain), values(&bias)])
        }
        "LINEAR_ACCELERATION" => {
            // the point S of a body turning at ω (body axes) with angular acceleration α moves
            // with a + α × S + ω × (ω × S); an accelerometer reads that minus gravity (so +g
            // upwards at rest), in its own axes
            let scene = Scene::accelerating(seed);
            let m = ConstantAcceleration::example();
            let (gain, bias) = gain_and_bias();
            let gravity = 9.79;
            let s = scene.lever_arm;
            let r = scene.robot_orientation();
            let alpha = m.axis * m.alpha;
            let point = r.inverse() * m.a + alpha.cross(&s) + scene.w.cross(&scene.w.cross(&s));
            let specific_force = point - r.inverse() * Vector3::new(0.0, 0.0, -gravity);
            let z = gain.component_mul(&(scene.q_os.inverse() * specific_force)) + bias;
            (scene, values(&z), vec![values(&gain), values(&bias), vec![gravity]])
        }
        "VECTOR_FIELD" => {
            let scene = moving(seed);
            let a = nalgebra::Matrix3::new(1.1, 0.05, -0.02, 0.03, 0.95, 0.04, -0.01, 0.02, 1.02);
            let (b, h) = (Vector3::new(3.0, -2.0, 1.0), Vector3::new(21.0, 1.5, -42.0));
            let z = a * (scene.sensor_orientation().inverse() * h) + b;
            let row_major: Vec<f64> = (0..9).map(|k| a[(k / 3, k % 3)]).collect();
            (scene, values(&z), vec![row_major, values(&b), values(&h)])
        }
        "FIXED_FEATURE_POSE" => {
            let scene = moving(seed);
            let feature = Vector3::new(3.0, -1.0, 2.0);
            let feature_orientation = UnitQuaternion::from_euler_angles(0.4, -1.1, 2.5);
            let mut z = values(&scene.in_sensor_frame(&feature));
            z.extend(quaternion_values(&(scene.sensor_orientation().inverse() * feature_orientation)));
            (scene, z, vec![values(&feature), quaternion_values(&feature_orientation)])
        }
        "FIXED_FEATURE_RANGE_BEARING" => {
            // even seeds: planar [ρ, β] of where the scan plane cuts the landmark's vertical
            // axis; odd seeds: spherical [ρ, β, ε] of the feature itself
            let scene = moving(seed);
            let feature = Vector3::new(3.0, -1.0, 2.0);
            let z = if seed.is_multiple_of(2) {
                let hit = scene.scan_plane_hit(&feature);
                vec![hit.x.hypot(hit.y), hit.y.atan2(hit.x)]
            } else {
                let f = scene.in_sensor_frame(&feature);
                vec![f.norm(), f.y.atan2(f.x), f.z.atan2(f.x.hypot(f.y))]
            };
            (scene, z, vec![values(&feature)])
        }
        "DISPLACEMENT" => {
            // the sensor frame's pose at both ends, composed by hand with nalgebra
            let scene = Scene::new(seed, Vector3::new(1.0, 0.2, -0.1), Vector3::new(0.3, -0.2, 0.9));
            let (x0, x1) = (&scene.poses[0], &scene.poses[1]);
            let (q0, q1) = (unit(&x0[3..]) * scene.q_os, unit(&x1[3..]) * scene.q_os);
            let p0 = position(x0) + unit(&x0[3..]) * scene.lever_arm;
            let dp = q0.inverse() * (scene.sensor_position() - p0);
            let dq = q0.inverse() * q1;
            (scene, vec![dp.x, dp.y, dp.z, dq.w, dq.i, dq.j, dq.k], vec![])
        }
        "ACKERMANN_KINEMATIC" => {
            // the rear-axle centre drives at v turning with the front wheels at δ: ω = v tan δ / l;
            // forwards on even seeds, in reverse on odd ones
            let (kv, ks, delta0, wheelbase) = (1.08, 0.93, 0.02, 2.7);
            let (v, delta): (f64, f64) = if seed.is_multiple_of(2) { (3.0, 0.3) } else { (-1.5, -0.25) };
            let turn = v * delta.tan() / wheelbase;
            let scene = Scene::with_sensor_twist(seed, Vector3::new(v, 0.0, 0.0), Vector3::new(0.0, 0.0, turn));
            // the readings the gains and offset turn into v and δ: speed = v/kv, steer = (δ − δ0)/ks
            let z = vec![v / kv, (delta - delta0) / ks];
            (scene, z, vec![vec![kv], vec![ks], vec![delta0], vec![wheelbase]])
        }
        "SKID_STEER_KINEMATIC" => {
            let (speed, turn, radius, baseline, slip) = (0.9, -0.7, 0.12, 0.75, 0.85);
            let scene = Scene::with_sensor_twist(seed, Vector3::new(speed, 0.0, 0.0), Vector3::new(0.0, 0.0, turn));
            // the wheels roll faster than the robot goes (speed/slip), and B stands in for L
            let rolling = speed / slip;
            let z = vec![(rolling - turn * baseline / 2.0) / radius, (rolling + turn * baseline / 2.0) / radius];
            (scene, z, vec![vec![radius], vec![baseline], vec![slip]])
        }
        "OMNIDIRECTIONAL_KINEMATIC" => {
            let (vx, vy, turn, radius) = (0.6, -0.4, 0.8, 0.05);
            let scene = Scene::with_sensor_twist(seed, Vector3::new(vx, vy, 0.0), Vector3::new(0.0, 0.0, turn));
            if seed.is_multiple_of(2) {
                // mecanum, half wheelbase 0.25, half track 0.2: rollers at 45° transmit v_x ± v_y
                let k = 0.25 + 0.2;
                let z = vec![
                    (vx - vy - k * turn) / radius,
                    (vx + vy + k * turn) / radius,
                    (vx + vy - k * turn) / radius,
                    (vx - vy + k * turn) / radius,
                ];
                (scene, z, vec![vec![radius], vec![k]])
            } else {
                // three omni wheels at 90°, 210°, 330°, 0.3 m out: each reads the rim speed of
                // the base point under it along its tangential drive direction, v + ω × p_i
                let base_radius = 0.3;
                let w = Vector3::new(0.0, 0.0, turn);
                let z = [90.0f64, 210.0, 330.0]
                    .iter()
                    .map(|deg| {
                        let (s, c) = deg.to_radians().sin_cos();
                        let (at, drive) = (Vector3::new(c, s, 0.0) * base_radius, Vector3::new(-s, c, 0.0));
                        drive.dot(&(Vector3::new(vx, vy, 0.0) + w.cross(&at))) / radius
                    })
                    .collect();
                (scene, z, vec![vec![radius], vec![base_radius]])
            }
        }
        other => panic!("no hand-simulated reading of {other} here: add one for every registered model"),
    }
}

/// `z` moved by `step` along axis `k` of its tangent space: Euclidean components are added to,
/// a quaternion z_q becomes z_q ⊗ exp(step e_j) (nalgebra's exponential).
fn perturbed(sensor_type: &str, z: &[f64], k: usize, step: f64) -> Vec<f64> {
    let mut out = z.to_vec();
    match kind(sensor_type).spec().quaternion_at {
        Some(at) if k >= at => {
            let mut axis = Vector3::zeros();
            axis[k - at] = step;
            let q = unit(&z[at..at + 4]) * UnitQuaternion::from_scaled_axis(axis);
            out[at..at + 4].copy_from_slice(&common::wxyz(&q));
        }
        _ => out[k] += step,
    }
    out
}

#[test]
fn every_sensor_type_gives_zero_error_for_a_hand_simulated_reading() {
    for kind in registry::builtin() {
        let sensor_type: &str = &kind.spec().name;
        for seed in 0..6 {
            let (scene, z, params) = simulated_reading(sensor_type, seed);
            let e = scene.error(sensor_type, &z, &params);
            assert_eq!(e.len(), kind.spec().error_dim(z.len()));
            let worst = e.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            assert!(worst < 1e-10, "{} (seed {seed}): error {e:?} for a consistent reading", sensor_type);
            // e = ẑ − z: moving z by +0.01 along its tangent axis k moves e[k] by −0.01 and leaves
            // the rest
            for k in 0..kind.spec().covariance_dim(z.len()) {
                let eb = scene.error(sensor_type, &perturbed(sensor_type, &z, k, 0.01), &params);
                for (i, value) in eb.iter().enumerate() {
                    let want = if i == k { -0.01 } else { 0.0 };
                    assert!(
                        (value - want).abs() < 1e-10,
                        "{}: e[{i}] = {value} after z moves by 0.01 along axis {k}",
                        sensor_type
                    );
                }
            }
        }
    }
}

#[test]
fn bearings_are_compared_on_the_circle() {
    let (scene, z, params) = simulated_reading("FIXED_FEATURE_RANGE_BEARING", 1);
    for turns in [-2.0, -1.0, 1.0, 3.0] {
        // the same direction written with another multiple of 2π is the same reading
        let mut shifted = z.clone();
        shifted[1] += turns * 2.0 * PI;
        shifted[2] += turns * 2.0 * PI;
        let e = scene.error("FIXED_FEATURE_RANGE_BEARING", &shifted, &params);
        assert!(e.iter().all(|v| v.abs() < 1e-9), "{turns} turns: {e:?}");
    }
    // across the ±π cut: a reading 0.01 rad past π is an error of −0.01, not 2π − 0.01
    let feature = Vector3::new(-2.0, 1e-3, 0.0);
    let sensor_frame = Scene::new(9, Vector3::zeros(), Vector3::zeros());
    let world = position(sensor_frame.reference())
        + sensor_frame.robot_orientation() * sensor_frame.lever_arm
        + sensor_frame.sensor_orientation() * feature;
    let true_bearing = feature.y.atan2(feature.x); // just below π
    let z = [feature.norm(), true_bearing + 0.01 - 2.0 * PI];
    let e = sensor_frame.error("FIXED_FEATURE_RANGE_BEARING", &z, &[world.as_slice().to_vec()]);
    assert!((e[0]).abs() < 1e-9 && (e[1] + 0.01).abs() < 1e-9, "{e:?}");
}

#[test]
fn a_planar_range_bearing_reading_does_not_see_the_landmark_height() {
    for seed in [0, 2, 4] {
        let (scene, z, params) = simulated_reading("FIXED_FEATURE_RANGE_BEARING", seed);
        assert_eq!(z.len(), 2);
        let mut taller = params[0].clone();
        taller[2] += 1.5;
        let e = scene.error("FIXED_FEATURE_RANGE_BEARING", &z, &[taller]);
        assert!(e.iter().all(|v| v.abs() < 1e-10), "{e:?}");
        // while a spatial reading does
        let f = scene.in_sensor_frame(&vector(&params[0]));
        let spatial = [f.norm(), f.y.atan2(f.x), f.z.atan2(f.x.hypot(f.y))];
        let mut taller = params[0].clone();
        taller[2] += 0.1;
        let e = scene.error("FIXED_FEATURE_RANGE_BEARING", &spatial, &[taller]);
        assert!(e.iter().any(|v| v.abs() > 1e-3), "{e:?}");
    }
}

#[test]
fn accelerometer_at_rest_reads_gravity_upwards() {
    // standing still and level: f = −g_W = [0, 0, +g] in the robot axes, through a tilted mount
    let x = Domain::SE3.identity();
    let q_os = UnitQuaternion::from_euler_angles(0.3, -0.2, 0.1);
    let g = roamfree_core::sensors::linear_acceleration::STANDARD_GRAVITY;
    let z = q_os.inverse() * Vector3::new(0.0, 0.0, g);
    let values = [vec![0.2, 0.0, 0.1], common::wxyz(&q_os).to_vec(), vec![1.0; 3], vec![0.0; 3], vec![g]];
    let poses = [x.clone(), x.clone(), x];
    let e = error(kind("LINEAR_ACCELERATION").as_ref(), z.as_slice(), &[0.0, 0.1, 0.2], &poses, &values);
    assert!(e.amax() < 1e-12, "{e}");
}

#[test]
fn diff_drive_twist_is_equation_3_and_its_constraints_see_slip() {
    let (radius, baseline) = (0.15, 0.5);
    let (left, right) = (4.0, 6.0);
    let params: [&[f64]; 2] = [&[radius], &[baseline]];
    let (v, w) = kind("DIFF_DRIVE_KINEMATIC").sensor_twist(&params, &[left, right]).unwrap();
    // v = r/2 (ω_r + ω_l) = 0.75, ω = r/L (ω_r − ω_l) = 0.6
    assert_close(&v, &Vector3::new(0.75, 0.0, 0.0), EXACT, "v");
    assert_close(&w, &Vector3::new(0.0, 0.0, 0.6), EXACT, "ω");
    assert_eq!(kind("DIFF_DRIVE_KINEMATIC").sensor_twist(&params, &[left, right]), Some((v, w)));
    // side slip, vertical speed, roll and pitch rates appear as-is in the constraint components
    let x0 = Domain::SE3.identity();
    let slip = Vector3::new(0.75, 0.2, -0.05);
    let tumble = Vector3::new(0.03, -0.04, 0.6);
    let x1 = constant_twist_step(&x0, &slip, &tumble, 0.05);
    let values = [vec![0.0; 3], vec![1.0, 0.0, 0.0, 0.0], vec![radius], vec![baseline]];
    let e = error(kind("DIFF_DRIVE_KINEMATIC").as_ref(), &[left, right], &[0.0, 0.05], &[x0, x1], &values);
    let want = [0.0, 0.0, 0.2, -0.05, 0.03, -0.04];
    for k in 0..6 {
        assert!((e[k] - want[k]).abs() < 1e-10, "e = {e}, want {want:?}");
    }
    // the error covariance: the reading's for the wheels, σ² of the constraints elsewhere
    let reading_cov = nalgebra::DMatrix::from_row_slice(2, 2, &[0.04, 0.01, 0.01, 0.09]);
    let cov = kind("DIFF_DRIVE_KINEMATIC").spec().error_covariance(&reading_cov, &[0.1, 0.2, 0.3, 0.4]);
    assert_eq!(cov.view((0, 0), (2, 2)), reading_cov.view((0, 0), (2, 2)));
    for (k, s) in [0.1f64, 0.2, 0.3, 0.4].iter().enumerate() {
        assert!((cov[(k + 2, k + 2)] - s * s).abs() < 1e-17);
    }
    assert_eq!(cov.iter().filter(|v| **v != 0.0).count(), 8);
}

// --- the new kinematic masters: their twist inverts the hand-written inverse kinematics ---

#[test]
fn ackermann_twist_is_the_bicycle_model() {
    let (kv, ks, delta0, wheelbase) = (1.05, 0.9, -0.03, 2.5);
    let params: [&[f64]; 4] = [&[kv], &[ks], &[delta0], &[wheelbase]];
    let (speed, steer) = (4.0, 0.25);
    // v = 1.05·4 = 4.2; δ = 0.9·0.25 − 0.03 = 0.195; ω = 4.2 tan(0.195)/2.5
    let (v, w) = kind("ACKERMANN_KINEMATIC").sensor_twist(&params, &[speed, steer]).unwrap();
    assert_close(&v, &Vector3::new(4.2, 0.0, 0.0), EXACT, "v");
    assert_close(&w, &Vector3::new(0.0, 0.0, 4.2 * 0.195f64.tan() / 2.5), EXACT, "ω");
}

#[test]
fn ackermann_at_rest_keeps_the_yaw_rate_at_zero_and_ignores_the_steering() {
    // below the minimum speed the steering component is (l ω − v tan δ) cos²δ / (ks v_min):
    // zero for a car at rest whatever the steering, proportional to a yaw rate otherwise
    let (ks, wheelbase) = (0.9, 2.5);
    let params = [vec![1.0], vec![ks], vec![0.0], vec![wheelbase]];
    let at_rest = Scene::with_sensor_twist(3, Vector3::zeros(), Vector3::zeros());
    for steer in [-0.5, 0.0, 0.4] {
        let e = at_rest.error("ACKERMANN_KINEMATIC", &[0.0, steer], &params);
        assert!(e.iter().all(|v| v.abs() < 1e-10), "at rest, steer {steer}: {e:?}");
    }
    let spinning = Scene::with_sensor_twist(3, Vector3::zeros(), Vector3::new(0.0, 0.0, 0.02));
    let e = spinning.error("ACKERMANN_KINEMATIC", &[0.0, 0.3], &params);
    let delta: f64 = ks * 0.3;
    let want = wheelbase * 0.02 * delta.cos().powi(2) / (ks * roamfree_core::sensors::ackermann::STEER_MIN_SPEED);
    assert!((e[1] - want).abs() < 1e-10, "e = {e:?}, want e[1] = {want}");
}

#[test]
fn skid_steer_twist_scales_the_speed_by_the_slip_and_the_turn_by_the_baseline() {
    let (r, baseline, slip) = (0.1, 0.8, 0.9);
    let params: [&[f64]; 3] = [&[r], &[baseline], &[slip]];
    // v = 0.9 · 0.1/2 · (5 + 3) = 0.36, ω = 0.1/0.8 · (5 − 3) = 0.25
    let (v, w) = kind("SKID_STEER_KINEMATIC").sensor_twist(&params, &[3.0, 5.0]).unwrap();
    assert_close(&v, &Vector3::new(0.36, 0.0, 0.0), EXACT, "v");
    assert_close(&w, &Vector3::new(0.0, 0.0, 0.25), EXACT, "ω");
}

#[test]
fn omnidirectional_twist_inverts_both_wheel_layouts() {
    let mut rng = SampleRng::new(11);
    for _ in 0..10 {
        let (vx, vy, turn) = (rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-2.0, 2.0));
        let (r, k) = (0.05, 0.4);
        let params: [&[f64]; 2] = [&[r], &[k]];
        let mecanum =
            [(vx - vy - k * turn) / r, (vx + vy + k * turn) / r, (vx + vy - k * turn) / r, (vx - vy + k * turn) / r];
        // three wheels: the rim speed along each tangential drive direction, by the cross product
        let three: Vec<f64> = [90.0f64, 210.0, 330.0]
            .iter()
            .map(|deg| {
                let (s, c) = deg.to_radians().sin_cos();
                let rim =
                    Vector3::new(vx, vy, 0.0) + Vector3::new(0.0, 0.0, turn).cross(&Vector3::new(c * k, s * k, 0.0));
                Vector3::new(-s, c, 0.0).dot(&rim) / r
            })
            .collect();
        for z in [mecanum.to_vec(), three] {
            let (v, w) = kind("OMNIDIRECTIONAL_KINEMATIC").sensor_twist(&params, &z).unwrap();
            assert_close(&v, &Vector3::new(vx, vy, 0.0), 1e-12, "v");
            assert_close(&w, &Vector3::new(0.0, 0.0, turn), 1e-12, "ω");
        }
    }
    // an inconsistent mecanum reading (one wheel off by 1 rad/s) gets the least-squares twist:
    // the error over the four wheels is ±1/4 each, not 1 on one wheel
    let params: [&[f64]; 2] = [&[0.05], &[0.4]];
    let (v, w) = kind("OMNIDIRECTIONAL_KINEMATIC").sensor_twist(&params, &[1.0, 0.0, 0.0, 0.0]).unwrap();
    // v_x = r/4 Σ, v_y = r/4 (−fl + fr + rl − rr), ω = r/(4k) (−fl + fr − rl + rr)
    assert_close(&v, &Vector3::new(0.0125, -0.0125, 0.0), 1e-12, "v");
    assert_close(&w, &Vector3::new(0.0, 0.0, -0.05 / 1.6), 1e-12, "ω");
}

// --- order 2 on a constant-acceleration trajectory ---------------------------------------

/// Position p₀ + v₀ t + ½ a t², orientation q₀ exp(n (ω₀ t + ½ α t²)) about a fixed axis n.
struct ConstantAcceleration {
    p0: Vector3<f64>,
    v0: Vector3<f64>,
    a: Vector3<f64>,
    q0: UnitQuaternion<f64>,
    axis: Vector3<f64>,
    w0: f64,
    alpha: f64,
}

impl ConstantAcceleration {
    fn example() -> Self {
        Self {
            p0: Vector3::new(1.0, -2.0, 0.5),
            v0: Vector3::new(0.7, 0.3, -0.2),
            a: Vector3::new(-0.4, 1.1, 0.25),
            q0: UnitQuaternion::from_euler_angles(0.2, -0.4, 1.3),
            axis: Vector3::new(0.36, -0.48, 0.8),
            w0: 0.9,
            alpha: -1.7,
        }
    }

    fn rotation(&self, t: f64) -> UnitQuaternion<f64> {
        self.q0 * UnitQuaternion::from_scaled_axis(self.axis * (self.w0 * t + 0.5 * self.alpha * t * t))
    }

    fn position(&self, t: f64) -> Vector3<f64> {
        self.p0 + self.v0 * t + self.a * (0.5 * t * t)
    }

    fn pose(&self, t: f64) -> Vec<f64> {
        pose(&self.position(t), &self.rotation(t))
    }

    /// World position of a point fixed at `s` in the body.
    fn point(&self, t: f64, s: &Vector3<f64>) -> Vector3<f64> {
        self.position(t) + self.rotation(t) * s
    }
}

#[test]
fn central_differences_of_three_poses_give_the_true_acceleration() {
    let m = ConstantAcceleration::example();
    let t1 = 0.8;
    for (dt1, dt2) in [(0.05, 0.05), (0.02, 0.09)] {
        let times = [t1 - dt1, t1, t1 + dt2];
        let poses: Vec<Vec<f64>> = times.iter().map(|&t| m.pose(t)).collect();
        let refs: Vec<&[f64]> = poses.iter().map(|p| p.as_slice()).collect();
        let state = predict_sensor_state(&refs, &times, &[0.0; 3], &[1.0, 0.0, 0.0, 0.0]);
        let r1 = m.rotation(t1);
        // second differences are exact on quadratics, even unevenly spaced
        assert_close(&state.acceleration, &(r1.inverse() * m.a), 1e-9, "acceleration");
        assert_close(&state.angular_acceleration, &(m.axis * m.alpha), 1e-9, "angular acceleration");
        assert_close(&state.position, &m.position(t1), EXACT, "position");
        if dt1 == dt2 {
            // first differences are exact at the centre of an even stencil
            assert_close(&state.velocity, &(r1.inverse() * (m.v0 + m.a * t1)), 1e-9, "velocity");
            assert_close(&state.angular_velocity, &(m.axis * (m.w0 + m.alpha * t1)), 1e-9, "angular velocity");
        }
    }
}

#[test]
fn order_2_state_of_an_offset_sensor_is_the_motion_of_its_point() {
    let m = ConstantAcceleration::example();
    let (t1, dt) = (0.8, 0.05);
    let lever_arm = Vector3::new(0.3, -0.2, 0.5);
    let q_os = UnitQuaternion::from_euler_angles(-0.3, 0.2, 0.6);
    let times = [t1 - dt, t1, t1 + dt];
    let poses: Vec<Vec<f64>> = times.iter().map(|&t| m.pose(t)).collect();
    let refs: Vec<&[f64]> = poses.iter().map(|p| p.as_slice()).collect();
    let state = predict_sensor_state(&refs, &times, lever_arm.as_slice(), &common::wxyz(&q_os));
    // differentiate the sensor point's world trajectory numerically, read it in sensor axes
    let h = 1e-3;
    let (before, at, after) = (m.point(t1 - h, &lever_arm), m.point(t1, &lever_arm), m.point(t1 + h, &lever_arm));
    let to_sensor = (m.rotation(t1) * q_os).inverse();
    let velocity = to_sensor * ((after - before) / (2.0 * h));
    let acceleration = to_sensor * ((after - 2.0 * at + before) / (h * h));
    assert_close(&state.velocity, &velocity, 1e-6, "velocity of the sensor point");
    assert_close(&state.acceleration, &acceleration, 1e-5, "acceleration of the sensor point");
    assert_close(&state.position, &at, EXACT, "position of the sensor point");
    assert_close(&state.angular_velocity, &(q_os.inverse() * m.axis * (m.w0 + m.alpha * t1)), 1e-9, "rate");
    assert_close(&state.angular_acceleration, &(q_os.inverse() * m.axis * m.alpha), 1e-9, "angular acceleration");
}

#[test]
fn sensor_state_of_order_0_evaluates_with_dual_numbers_too() {
    // the predictor is generic: Dual64 gives the same real part as f64
    use num_dual::Dual64;
    let mut rng = SampleRng::new(4);
    let x = random_point(Domain::SE3, &mut rng);
    let s = rng.normal_vector(3, 0.5);
    let q = rng.unit_quaternion();
    let lift = |v: &[f64]| v.iter().map(|&r| Dual64::cst(r)).collect::<Vec<_>>();
    let plain = predict_sensor_state(&[&x], &[0.0], &s, &q);
    let dual = predict_sensor_state(&[&lift(&x)], &[0.0], &lift(&s), &lift(&q));
    for k in 0..3 {
        assert_eq!(dual.position[k].re, plain.position[k]);
    }
    assert_eq!(dual.orientation.w.re, plain.orientation.w);
}

#[test]
fn displacement_error_is_the_rotation_vector_of_a_perturbed_relative_rotation() {
    let (scene, z, params) = simulated_reading("DISPLACEMENT", 3);
    // the reported relative rotation is off by a known small rotation ε (z_q = Δq ⊗ exp(−ε))
    let eps = Vector3::new(0.01, -0.02, 0.015);
    let zq = unit(&z[3..]) * UnitQuaternion::from_scaled_axis(-eps);
    let mut bumped = z.clone();
    bumped[3..].copy_from_slice(&common::wxyz(&zq));
    let e = scene.error("DISPLACEMENT", &bumped, &params);
    // e_rot = log(z_q⁻¹ Δq̂) = ε
    assert_close(&Vector3::new(e[3], e[4], e[5]), &eps, 1e-12, "rotation error");
    assert!(e[..3].iter().all(|v| v.abs() < 1e-12));
}
