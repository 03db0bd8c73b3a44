//! Poses the graph does not hold as nodes: predicted by the master's kinematics (a new node's
//! initial guess, and beyond the newest pose from the actuator set-points, the paper's section
//! 3.3), extrapolated from the latest estimates, or interpolated inside the window.

use nalgebra::Vector3;

use super::sensors::SensorId;
use super::PoseGraph;
use crate::manifold::Domain;
use crate::sensors::frame;

impl PoseGraph {
    /// The pose `dt` after the pose value `from` (at time `t_from`), moving with the twist the
    /// kinematic `sensor`'s reading (or set-point) `z` implies, at the parameter values of the
    /// time it arrives at.
    pub(super) fn predict_with(&self, sensor: SensorId, z: &[f64], from: &[f64], t_from: f64, dt: f64) -> Vec<f64> {
        let s = self.sensors.get(sensor);
        let t = t_from + dt;
        let values: Vec<Vec<f64>> = s.parameter_names().iter().map(|n| self.value_at(n, t)).collect();
        let refs: Vec<&[f64]> = values.iter().map(|p| p.as_slice()).collect();
        let (v_s, w_s) = s.kind.sensor_twist(&refs, z).expect("only kinematic sensors predict");
        let (v_o, w_o) = frame::robot_twist_from_sensor(
            &v_s,
            &w_s,
            &self.value_at(&s.displacement, t),
            &self.value_at(&s.misalignment, t),
        );
        frame::integrate_twist(from, &v_o, &w_o, dt)
    }

    /// Store an actuator set-point of a kinematic `sensor` (validated by the caller). Returns
    /// whether it is kept: `false` if a later one was already in force at the newest pose, so
    /// that it can never be used.
    pub fn add_set_point(&mut self, sensor: SensorId, t: f64, u: Vec<f64>) -> bool {
        let newest = self.newest().0;
        let set_points = &mut self.sensors.get_mut(sensor).set_points;
        set_points.insert(t, u);
        set_points.forget_before(newest);
        set_points.in_force_at(t).is_some_and(|(since, _)| since == t)
    }

    /// The master's pose at `t` ≥ the newest pose, integrated from the newest pose: over each
    /// stretch between set-point changes, with the master's set-point in force at its start or,
    /// lacking one, the master's last reading (constant twist). `None` if some stretch has
    /// neither; panics without a master (the caller checks).
    pub fn predict_beyond_newest(&self, t: f64) -> Option<Vec<f64>> {
        let master = self.sensors.master().expect("predict needs a master");
        let (t_newest, newest) = self.newest();
        if t == t_newest {
            return Some(self.factors.variable(newest).value.clone());
        }
        let set_points = self.sensors.get(master).set_points();
        let mut stops = set_points.changes_between(t_newest, t);
        stops.push(t);
        let (mut from, mut x) = (t_newest, self.factors.variable(newest).value.clone());
        for to in stops {
            let z = match set_points.in_force_at(from) {
                Some((_, u)) => u,
                None => self.last_master_reading.as_deref()?,
            };
            x = self.predict_with(master, z, &x, from, to - from);
            from = to;
        }
        Some(x)
    }

    /// The pose at `t` ≥ the newest pose by constant-acceleration extrapolation of the last three
    /// pose estimates: the body twists of the last two intervals, `ξ₁` and `ξ₂` (at their
    /// mid-times m₁, m₂), are extended linearly, `ξ(s) = ξ₂ + (ξ₂ − ξ₁)(s − m₂)/(m₂ − m₁)`, and
    /// integrated from the newest pose (midpoint twist over `STEPS` sub-intervals). With two
    /// poses, constant twist; with one, the pose itself.
    pub fn extrapolate_constant_acceleration(&self, t: f64) -> Vec<f64> {
        const STEPS: usize = 32;
        let recent: Vec<(f64, Vec<f64>)> =
            self.timeline.iter().rev().take(3).map(|(k, v)| (k, self.factors.variable(v).value.clone())).collect();
        let (t_newest, newest) = recent[0].clone();
        if recent.len() == 1 || t <= t_newest {
            return newest;
        }
        let (t1, x1) = &recent[1];
        let (v2, w2) = frame::twist_between(x1, &newest, t_newest - t1);
        let m2 = 0.5 * (t1 + t_newest);
        let (dv, dw) = match recent.get(2) {
            Some((t0, x0)) => {
                let (v1, w1) = frame::twist_between(x0, x1, t1 - t0);
                let m1 = 0.5 * (t0 + t1);
                ((v2 - v1) / (m2 - m1), (w2 - w1) / (m2 - m1))
            }
            None => (Vector3::zeros(), Vector3::zeros()),
        };
        let h = (t - t_newest) / STEPS as f64;
        let mut x = newest;
        for k in 0..STEPS {
            let s = t_newest + (k as f64 + 0.5) * h;
            x = frame::integrate_twist(&x, &(v2 + dv * (s - m2)), &(w2 + dw * (s - m2)), h);
        }
        x
    }

    /// The pose at `t` inside the window, interpolated between the bracketing pose nodes:
    /// `x(t) = x_a ⊞ u (x_b ⊟ x_a)`, u = (t − t_a)/(t_b − t_a) (linear in position, constant
    /// rate in rotation). `None` outside [first pose, newest pose].
    pub fn interpolate_pose(&self, t: f64) -> Option<Vec<f64>> {
        if let Some(id) = self.timeline.at(t) {
            return Some(self.factors.variable(id).value.clone());
        }
        let ((ta, a), (tb, b)) = self.timeline.bracket(t)?;
        let (xa, xb) = (&self.factors.variable(a).value, &self.factors.variable(b).value);
        let u = (t - ta) / (tb - ta);
        let delta: Vec<f64> = Domain::SE3.minus(xb, xa).iter().map(|d| d * u).collect();
        Some(Domain::SE3.plus(xa, &delta))
    }
}
