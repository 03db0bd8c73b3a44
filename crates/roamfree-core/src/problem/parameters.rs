//! Calibration parameters through the façade: add (constant or time-varying), share, set, fix,
//! read, and priors on parameters and poses. Domains are checked wherever a parameter is
//! created, shared or replaced: a parameter some sensor reads has the domain that sensor reads.

use nalgebra::DMatrix;

use super::error::{positive, within};
use super::{Error, FusionProblem, Result};
use crate::manifold::Domain;
use crate::params::{ProcessModel, TimeDependency, TimeVaryingParameter};
use crate::sensors::{DISPLACEMENT_DOMAIN, MISALIGNMENT_DOMAIN};
use crate::solve::{Variable, Whitener};

/// The largest Lanczos kernel size: a reading of a limited-bandwidth parameter combines `2a`
/// samples, so this bounds the size of one factor (and the memory a typo can ask for).
pub const MAX_LANCZOS_SIZE: usize = 16;

/// Bandwidths of limited-bandwidth parameters (Hz): below, the samples are days apart and the
/// kernel's weights underflow; above, a reading needs samples closer than a tenth of a
/// millisecond.
pub const BANDWIDTH_RANGE: (f64, f64) = (1e-6, 5e3);
/// Spacings of linearly interpolated parameters (s), for the same reasons.
pub const SPACING_RANGE: (f64, f64) = (1e-4, 1e6);

impl FusionProblem {
    /// Add a constant parameter, or enable one that stands at its sensor's nominal value (a
    /// gain, a bias, gravity): it then takes `value` and `fixed` like any other.
    pub fn add_parameter(&mut self, name: &str, domain: Domain, value: &[f64], fixed: bool) -> Result<()> {
        // a sensor's default placement (fixed zero / identity) is there to be replaced too
        let placeholder = self.graph.parameters().is_placeholder(name)
            || (self.graph.is_default_placement(name) && self.parameter_domain(name).ok() == Some(domain));
        if self.graph.parameters().contains(name) && !placeholder {
            return Err(Error::DuplicateParameter { parameter: name.into() });
        }
        let value = domain.validate(value).map_err(|source| Error::InvalidValue { what: name.into(), source })?;
        self.check_expected_domain(name, domain)?;
        if placeholder {
            self.graph.enable_placeholder(name, value, fixed);
        } else {
            self.graph.add_parameter(name, Variable::new(domain, value, fixed));
        }
        Ok(())
    }

    /// Add a time-varying parameter (limited bandwidth or linearly interpolated samples,
    /// optionally tied by a process model; see [`crate::params`]). It may replace a sensor's
    /// default placement or a nominal placeholder that no edge reads yet.
    pub fn add_time_varying_parameter(
        &mut self,
        name: &str,
        domain: Domain,
        value: &[f64],
        fixed: bool,
        time: TimeDependency,
        process: ProcessModel,
    ) -> Result<()> {
        let replaceable = self.graph.parameters().is_placeholder(name) || self.graph.is_default_placement(name);
        // an existing parameter may only be replaced while it is a placeholder no edge reads yet
        if self.graph.parameters().contains(name) && (!replaceable || self.graph.parameter_in_use(name)) {
            return Err(Error::DuplicateParameter { parameter: name.into() });
        }
        let value = domain.validate(value).map_err(|source| Error::InvalidValue { what: name.into(), source })?;
        self.check_expected_domain(name, domain)?;
        match time {
            TimeDependency::Constant => return self.add_parameter(name, domain, &value, fixed),
            TimeDependency::LimitedBandwidth { bandwidth, a } => {
                within(format!("parameter '{name}': the bandwidth (Hz)"), bandwidth, BANDWIDTH_RANGE)?;
                if !(1..=MAX_LANCZOS_SIZE).contains(&a) {
                    return Err(Error::OutOfRange {
                        what: format!("parameter '{name}': the Lanczos kernel size a"),
                        expected: format!("an integer from 1 to {MAX_LANCZOS_SIZE}"),
                        value: a as f64,
                    });
                }
            }
            TimeDependency::LinearInterpolation { spacing } => {
                within(format!("parameter '{name}': the spacing (s)"), spacing, SPACING_RANGE)?;
            }
        }
        let n = domain.tangent_dim();
        let check_cov = |cov: &DMatrix<f64>, what: &str| {
            Whitener::from_covariance(cov, n)
                .map(|_| ())
                .map_err(|e| Error::InvalidTimeDependency { parameter: name.into(), what: format!("{what}: {e}") })
        };
        match &process {
            ProcessModel::None => {}
            ProcessModel::RandomWalk { q } => check_cov(q, "random-walk covariance")?,
            ProcessModel::GaussMarkov { tau, sigma } => {
                positive(format!("parameter '{name}': the Gauss-Markov time constant (s)"), *tau)?;
                check_cov(sigma, "Gauss-Markov covariance")?
            }
        }
        let parameter = TimeVaryingParameter::new(domain, value, fixed, time, process, self.t0);
        self.graph.add_time_varying(name, parameter);
        Ok(())
    }

    /// The domain a parameter of this name must have: the one a sensor reads under it, or a
    /// placement's. `None` if nothing constrains it.
    fn expected_domain(&self, name: &str) -> Option<Domain> {
        for s in self.graph.sensors().iter() {
            if name == s.displacement() || name == format!("{}_displacement", s.name()) {
                return Some(DISPLACEMENT_DOMAIN);
            }
            if name == s.misalignment() || name == format!("{}_misalignment", s.name()) {
                return Some(MISALIGNMENT_DOMAIN);
            }
            if let Some(p) = s.spec().parameters.iter().find(|p| p.name_for(s.name()) == name) {
                return Some(p.domain);
            }
        }
        None
    }

    /// If `name` is a parameter some sensor reads (or a placement), its domain must be that one.
    fn check_expected_domain(&self, name: &str, got: Domain) -> Result<()> {
        match self.expected_domain(name) {
            Some(expected) if expected != got => Err(Error::ParameterDomain { parameter: name.into(), expected, got }),
            _ => Ok(()),
        }
    }

    pub(crate) fn require_parameter(&self, name: &str) -> Result<()> {
        if self.graph.parameters().contains(name) {
            Ok(())
        } else {
            Err(Error::UnknownParameter { parameter: name.into() })
        }
    }

    /// Make parameter name `to` denote the parameter `from` (e.g. two gyroscopes of one IMU
    /// with one bias). `to` must not be read by any edge yet; if some sensor reads `to` (or `to`
    /// is a placement), the domains must agree.
    pub fn share_parameter(&mut self, from: &str, to: &str) -> Result<()> {
        let domain = self.parameter_domain(from)?;
        if self.graph.parameters().contains(to) && self.graph.parameter_in_use(to) {
            return Err(Error::ShareInUse { parameter: to.into() });
        }
        self.check_expected_domain(to, domain)?;
        self.graph.alias_parameter(to, from);
        Ok(())
    }

    /// Value of a constant parameter; a time-varying one needs a time ([`Self::get_parameter_at`]).
    pub fn get_parameter(&self, name: &str) -> Result<Vec<f64>> {
        self.require_parameter(name)?;
        if self.graph.parameters().time_varying(name).is_some() {
            return Err(Error::NeedsTime { parameter: name.into() });
        }
        Ok(self.graph.value_at(name, 0.0))
    }

    /// Value of a parameter at time `t` (any time for a constant one).
    pub fn get_parameter_at(&self, name: &str, t: f64) -> Result<Vec<f64>> {
        self.require_parameter(name)?;
        if !t.is_finite() {
            return Err(Error::NonFiniteTime { what: format!("parameter '{name}'"), t });
        }
        Ok(self.graph.value_at(name, t))
    }

    /// The samples of a time-varying parameter: (times, values); one sample at t0 for a constant.
    pub fn parameter_samples(&self, name: &str) -> Result<(Vec<f64>, Vec<Vec<f64>>)> {
        self.require_parameter(name)?;
        Ok(match self.graph.parameters().samples(name, self.graph.factors()) {
            Some(samples) => samples,
            None => (vec![self.t0], vec![self.graph.value_at(name, 0.0)]),
        })
    }

    pub fn parameter_domain(&self, name: &str) -> Result<Domain> {
        self.require_parameter(name)?;
        Ok(self.graph.parameters().domain(name, self.graph.factors()).expect("checked above"))
    }

    pub fn is_time_varying(&self, name: &str) -> Result<bool> {
        self.require_parameter(name)?;
        Ok(self.graph.parameters().time_varying(name).is_some())
    }

    pub fn parameter_names(&self) -> Vec<String> {
        self.graph.parameters().names()
    }

    pub fn set_parameter(&mut self, name: &str, value: &[f64]) -> Result<()> {
        self.set_parameter_value(name, value, None)
    }

    pub fn set_parameter_fixed(&mut self, name: &str, fixed: bool) -> Result<()> {
        self.require_parameter(name)?;
        self.graph.set_parameter_fixed(name, fixed);
        Ok(())
    }

    pub fn is_parameter_fixed(&self, name: &str) -> Result<bool> {
        self.require_parameter(name)?;
        let params = self.graph.parameters();
        Ok(match (params.time_varying(name), params.constant(name)) {
            (Some(p), _) => p.fixed,
            (None, Some(id)) => self.graph.factors().variable(id).fixed,
            (None, None) => unreachable!("checked above"),
        })
    }

    /// Set a parameter's value (every sample, and the initial value, if time-varying).
    pub(crate) fn set_parameter_value(&mut self, name: &str, value: &[f64], fixed: Option<bool>) -> Result<()> {
        let domain = self.parameter_domain(name)?;
        let value = domain.validate(value).map_err(|source| Error::InvalidValue { what: name.into(), source })?;
        self.graph.set_parameter(name, &value, fixed);
        Ok(())
    }

    /// A prior on parameter `name`: `value` with covariance `cov` (tangent space), at time
    /// `t` for a time-varying parameter.
    pub fn add_parameter_prior(&mut self, name: &str, value: &[f64], cov: &DMatrix<f64>, t: Option<f64>) -> Result<()> {
        let domain = self.parameter_domain(name)?;
        let value = domain.validate(value).map_err(|source| Error::InvalidValue { what: name.into(), source })?;
        let whitener = Whitener::from_covariance(cov, domain.tangent_dim())
            .map_err(|source| Error::PriorCovariance { what: format!("parameter '{name}'"), source })?;
        let t = match (self.graph.parameters().time_varying(name).is_some(), t) {
            (true, None) => return Err(Error::NeedsTime { parameter: name.into() }),
            (_, Some(t)) if !t.is_finite() => {
                return Err(Error::NonFiniteTime { what: format!("prior on parameter '{name}'"), t })
            }
            (_, t) => t.unwrap_or(0.0),
        };
        self.graph.add_parameter_prior(name, t, value, whitener);
        Ok(())
    }

    /// A prior on the pose node nearest to `t` (covariance in the tangent [δp (world), δθ
    /// (body)]); returns that node's time.
    pub fn add_pose_prior(&mut self, t: f64, pose: &[f64], cov: &DMatrix<f64>) -> Result<f64> {
        if !t.is_finite() {
            return Err(Error::NonFiniteTime { what: "pose prior".into(), t });
        }
        let pose =
            Domain::SE3.validate(pose).map_err(|source| Error::InvalidValue { what: "pose prior".into(), source })?;
        let whitener = Whitener::from_covariance(cov, 6)
            .map_err(|source| Error::PriorCovariance { what: "a pose".into(), source })?;
        Ok(self.graph.add_pose_prior(t, pose, whitener))
    }
}
