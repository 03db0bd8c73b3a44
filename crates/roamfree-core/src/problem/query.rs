//! Reading the estimate: poses (newest, predicted ahead, interpolated inside the window, the
//! trajectory) and marginal covariances of parameters and poses.

use nalgebra::DMatrix;

use super::{Error, FusionProblem, Result};
use crate::solve::{CovarianceRecoveryError, VarId};

impl FusionProblem {
    /// The robot pose at `t` ≥ the newest pose node, predicted by the master's kinematics from
    /// the newest pose estimate: piecewise, with the master's set-point in force at the start of
    /// each stretch (see [`Self::add_control`]) or, lacking one, the master's last reading; the
    /// motion over each stretch is the exact constant-twist motion. Inside the window, the pose
    /// interpolated between the bracketing nodes. Nothing is added to the graph.
    pub fn predict_pose(&self, t: f64) -> Result<Vec<f64>> {
        if !t.is_finite() {
            return Err(Error::NonFiniteTime { what: "predict".into(), t });
        }
        let master = self.graph.sensors().master().ok_or(Error::NoMaster)?;
        let newest = self.graph.newest().0;
        if t < newest {
            return self.interpolate(t);
        }
        self.check_horizon(t)?;
        let name = self.graph.sensors().get(master).name().to_string();
        if let Some(parameter) = self.graph.missing_parameters(master).into_iter().next() {
            return Err(Error::MissingParameter { sensor: name, parameter });
        }
        let x = match self.graph.predict_beyond_newest(t) {
            Some(x) => x,
            // neither a set-point nor a reading of the master: extrapolate the estimates
            None if self.graph.pose_count() >= 2 => self.graph.extrapolate_constant_acceleration(t),
            None => return Err(Error::NothingToPredictWith { sensor: name, from: newest }),
        };
        finite_prediction(t, x)
    }

    /// The pose at `t` ≥ the newest pose by constant-acceleration extrapolation of the latest
    /// pose estimates, whatever the set-points; inside the window, interpolated.
    pub fn predict_constant_acceleration(&self, t: f64) -> Result<Vec<f64>> {
        if !t.is_finite() {
            return Err(Error::NonFiniteTime { what: "predict".into(), t });
        }
        if t < self.graph.newest().0 {
            return self.interpolate(t);
        }
        self.check_horizon(t)?;
        finite_prediction(t, self.graph.extrapolate_constant_acceleration(t))
    }

    /// A prediction reaches no further ahead of the newest pose than a reading may be.
    fn check_horizon(&self, t: f64) -> Result<()> {
        let newest = self.graph.newest().0;
        match self.graph.max_time_gap() {
            Some(gap) if t - newest > gap => Err(Error::PredictTooFarAhead { t, newest, gap }),
            _ => Ok(()),
        }
    }

    fn interpolate(&self, t: f64) -> Result<Vec<f64>> {
        self.graph.interpolate_pose(t).ok_or(Error::PredictBeforeWindow { t, first: self.graph.first_time() })
    }

    pub fn newest_pose(&self) -> (f64, Vec<f64>) {
        (self.graph.newest().0, self.graph.newest_pose())
    }

    pub fn trajectory(&self) -> (Vec<f64>, Vec<Vec<f64>>) {
        self.graph.trajectory()
    }

    /// Marginal covariance of a constant parameter at the current estimate, in its tangent
    /// space (R^n: the value itself; quaternion: δθ of `q ⊗ exp(δθ)`, body frame; see
    /// [`crate::solve::covariance`]). Zero if the parameter is fixed. Computed on request: one
    /// sparse factorization of JᵀJ.
    pub fn parameter_covariance(&mut self, name: &str) -> Result<DMatrix<f64>> {
        self.require_parameter(name)?;
        let Some(id) = self.graph.parameters().constant(name) else {
            return Err(Error::TimeVaryingCovariance { parameter: name.into() });
        };
        self.marginal_covariance(id, &format!("parameter '{name}'"))
    }

    /// Marginal covariance of the pose node nearest to `t` (the earlier one on a tie), 6×6 on
    /// the pose tangent `[δp (world, m), δθ (body, rad)]` (`x = [p + δp, q ⊗ exp(δθ)]`), at the
    /// current estimate; returns the node's time with it. Zero for a fixed pose (e.g. x0).
    pub fn pose_covariance(&mut self, t: f64) -> Result<(f64, DMatrix<f64>)> {
        if !t.is_finite() {
            return Err(Error::NonFiniteTime { what: "pose covariance".into(), t });
        }
        let (node_time, id) = self.graph.nearest_pose(t);
        Ok((node_time, self.marginal_covariance(id, &format!("the pose at t={node_time}"))?))
    }

    fn marginal_covariance(&mut self, id: VarId, what: &str) -> Result<DMatrix<f64>> {
        let mut blocks = self.solver.marginal_covariances(self.graph.factors(), &[id]).map_err(|e| {
            let reason = match e {
                CovarianceRecoveryError::Unconstrained(_) => {
                    "it is free but no reading constrains it, so its covariance is unbounded (fix it or add a prior)"
                }
                CovarianceRecoveryError::Singular => {
                    "the information matrix JᵀJ is singular at the current estimate: some free variable is not \
                     determined by the readings, so covariances are unbounded (fix it or add a prior)"
                }
            };
            Error::CovarianceUnavailable { what: what.into(), reason: reason.into() }
        })?;
        Ok(blocks.remove(0))
    }
}

/// A prediction far ahead (with no time gap limit) or from a huge set-point may overflow: an
/// error, not NaN.
fn finite_prediction(t: f64, x: Vec<f64>) -> Result<Vec<f64>> {
    if x.iter().all(|v| v.is_finite()) {
        Ok(x)
    } else {
        Err(Error::NonFinitePrediction { t })
    }
}
