//! Readings and actuator set-points through the façade: validated in full (sensor, time, size,
//! finiteness, quaternions, covariance, parameters the sensor needs) before the graph sees them.

use nalgebra::DMatrix;

use super::{Error, FusionProblem, Result};
use crate::graph::{Outcome, Reading};
use crate::manifold::Domain;

impl FusionProblem {
    /// Add a reading `z` of `sensor` at time `t` with covariance `cov` (of `z`; a quaternion in
    /// `z` counts for its 3 rotation-vector axes, [`crate::sensors::SensorSpec::covariance_dim`]).
    /// Returns what became of it; an `Err` means bad input and leaves the problem unchanged.
    pub fn add_measurement(&mut self, sensor: &str, t: f64, z: &[f64], cov: &DMatrix<f64>) -> Result<Outcome> {
        let id = self.sensor(sensor)?;
        self.check_time(sensor, t)?;
        let spec = self.graph.sensors().get(id).spec();
        if !spec.reading_dims.contains(&z.len()) {
            return Err(Error::WrongReadingSize {
                sensor: sensor.into(),
                sensor_type: spec.name.to_string(),
                t,
                expected: spec.reading_dims.to_vec(),
                got: z.len(),
            });
        }
        if let Some((index, &value)) = z.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(Error::NonFiniteReading { sensor: sensor.into(), t, index, value });
        }
        let mut z = z.to_vec();
        if let Some(at) = spec.quaternion_at {
            // the same rule as for quaternion parameters: refuse zero or far-from-unit norms,
            // normalize the rounding of typed-in or logged values
            let q = Domain::SO3.validate(&z[at..at + 4]).map_err(|source| Error::InvalidQuaternionReading {
                sensor: sensor.into(),
                t,
                at,
                source,
            })?;
            z[at..at + 4].copy_from_slice(&q);
        }
        // checked and factored once: the error's whitener extends the reading's (served from the
        // sensor's cache when the covariance repeats the last one)
        let n = spec.covariance_dim(z.len());
        let whitener = self.graph.error_whitener(id, cov, n).map_err(|source| Error::ReadingCovariance {
            sensor: sensor.into(),
            t,
            source,
        })?;
        if let Some(parameter) = self.graph.missing_parameters(id).into_iter().next() {
            return Err(Error::MissingParameter { sensor: sensor.into(), parameter });
        }
        Ok(self.graph.add_reading(Reading::new(id, t, z, whitener)))
    }

    /// A timestamp of `sensor`'s must be finite and not before t0.
    fn check_time(&self, sensor: &str, t: f64) -> Result<()> {
        if !t.is_finite() {
            return Err(Error::NonFiniteTime { what: format!("sensor '{sensor}'"), t });
        }
        if t < self.t0 {
            return Err(Error::TimeBeforeStart { sensor: sensor.into(), t, t0: self.t0 });
        }
        Ok(())
    }

    /// Add an actuator set-point `u` of the kinematic `sensor` at time `t` (the paper's section
    /// 3.3): what the controller commands the quantity the sensor reads to be, from `t` until the
    /// next set-point. It has the shape of the sensor's reading (e.g. wheel speeds, rad/s).
    /// [`Self::predict_pose`] uses the master's set-points. Returns whether it is kept (`false`:
    /// a later set-point was already in force at the newest pose, so this one can never apply).
    /// Validated like a reading; an `Err` leaves the problem unchanged.
    pub fn add_control(&mut self, sensor: &str, t: f64, u: &[f64]) -> Result<bool> {
        let id = self.sensor(sensor)?;
        let spec = self.graph.sensors().get(id).spec();
        if !spec.kinematic {
            return Err(Error::ControlNotKinematic { sensor: sensor.into(), sensor_type: spec.name.to_string() });
        }
        self.check_time(sensor, t)?;
        if !spec.reading_dims.contains(&u.len()) {
            return Err(Error::WrongControlSize {
                sensor: sensor.into(),
                sensor_type: spec.name.to_string(),
                t,
                expected: spec.reading_dims.to_vec(),
                got: u.len(),
            });
        }
        if let Some((index, &value)) = u.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(Error::NonFiniteControl { sensor: sensor.into(), t, index, value });
        }
        Ok(self.graph.add_set_point(id, t, u.to_vec()))
    }

    /// Number of set-points of `sensor` kept (bounded: see [`crate::graph::controls`]).
    pub fn control_count(&self, sensor: &str) -> Result<usize> {
        Ok(self.graph.sensors().get(self.sensor(sensor)?).set_points().len())
    }
}
