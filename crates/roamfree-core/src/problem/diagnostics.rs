//! Read-only diagnostics of the current estimate, for reports and observability checks.
//!
//! * [`FusionProblem::sensor_residuals`]: each edge of a sensor with its reading's time, its
//!   whitened residual `r = L⁻¹ e(x̂)` (Σ = L Lᵀ the reading's covariance; each component is
//!   N(0, 1) when the noise model is right), whether it is in the cost, whether an outlier rule
//!   (consensus) took it out, and the robust kernel's IRLS weight `ρ'(‖r‖²)` (1 without a
//!   kernel, or in Huber's quadratic region).
//! * [`FusionProblem::joint_parameter_covariance`]: the joint marginal covariance of several
//!   constant parameters, `(H⁻¹)_PP` with `H = JᵀJ` the Gauss-Newton information of the whitened
//!   (and robustly reweighted) residuals at x̂, in the parameters' tangent coordinates — the
//!   off-diagonal blocks included, which per-parameter covariances cannot give and an
//!   observability check needs: a direction of the parameter space the data do not determine
//!   shows as a large eigenvalue of this block.
//!
//! When H is singular (some free direction, a parameter's or a pose's, no reading determines),
//! H⁻¹ does not exist; rather than failing, the block is computed from `H + ε·D`, with
//! `D = diag(H)` floored at `1e-9·max diag(H)` and `ε = 1e-9`, and flagged `regularized`. The
//! damping is far below any determined curvature, so determined directions keep their
//! covariance (to a relative 1e-9), while an undetermined one gets a variance of the order of
//! `1 / (ε D_ii)` — enormous, as it should be, instead of an error that hides which parameter is
//! at fault. Nothing is written: both queries leave the problem as it was.

use faer::Mat;
use nalgebra::{DMatrix, DVector};

use super::{Error, FusionProblem, Result};
use crate::solve::normal_equations::{Layout, NormalEquations};

/// Relative damping of a singular information matrix (module comment).
pub const REGULARIZATION: f64 = 1e-9;
/// Floor of the damping's scaling, relative to the largest diagonal entry of H.
const MIN_SCALING: f64 = 1e-9;

/// One edge of a sensor at the current estimate.
#[derive(Clone, Debug, PartialEq)]
pub struct EdgeResidual {
    /// Time stamp of the reading the edge came from (s).
    pub t: f64,
    /// Whitened residual `L⁻¹ e` (before any robust reweighting).
    pub residual: Vec<f64>,
    /// Whether the edge enters the cost (its sensor is enabled and no outlier rule took it out).
    pub active: bool,
    /// Whether an outlier rule (consensus) took it out of the cost.
    pub outlier: bool,
    /// `ρ'(‖r‖²)` of the sensor's robust kernel (the IRLS weight of the squared residual); 1
    /// without a kernel.
    pub weight: f64,
}

/// The joint marginal covariance of a set of parameters.
#[derive(Clone, Debug)]
pub struct JointCovariance {
    /// The parameters, in the order asked for.
    pub names: Vec<String>,
    /// `(offset, tangent dimension)` of each parameter's block in `covariance`.
    pub blocks: Vec<(usize, usize)>,
    /// The joint covariance, tangent coordinates (zero rows and columns for fixed parameters).
    pub covariance: DMatrix<f64>,
    /// H was singular and was damped (module comment): large variances are undetermined
    /// directions, not estimates.
    pub regularized: bool,
    /// Parameters that are free but that no enabled edge reads: nothing determines them (their
    /// rows and columns are zero).
    pub unconstrained: Vec<String>,
}

impl FusionProblem {
    /// The edges of `sensor` with their whitened residuals at the current estimate, in reading
    /// time order (module comment).
    pub fn sensor_residuals(&self, sensor: &str) -> Result<Vec<EdgeResidual>> {
        let id = self.sensor(sensor)?;
        let kernel = self.graph.sensors().get(id).robust_kernel();
        let factors = self.graph.factors();
        let mut edges: Vec<EdgeResidual> = factors
            .factors
            .iter()
            .filter(|(f, _)| self.graph.sensor_of_factor(**f) == Some(id))
            .map(|(&f, entry)| {
                let r = entry.factor.residual(&factors.variables_of(entry.factor.as_ref()));
                EdgeResidual {
                    t: self.graph.time_of_factor(f).unwrap_or(f64::NAN),
                    weight: kernel.map_or(1.0, |k| k.weight(r.norm_squared())),
                    residual: r.iter().copied().collect(),
                    active: entry.enabled,
                    outlier: self.graph.is_outlier(f),
                }
            })
            .collect();
        edges.sort_by(|a, b| a.t.total_cmp(&b.t));
        Ok(edges)
    }

    /// Joint marginal covariance of the constant parameters `names` at the current estimate
    /// (module comment). Unknown names are `UnknownParameter`, time-varying ones
    /// `TimeVaryingCovariance`.
    pub fn joint_parameter_covariance(&self, names: &[String]) -> Result<JointCovariance> {
        let graph = self.graph.factors();
        let mut ids = Vec::with_capacity(names.len());
        for name in names {
            self.require_parameter(name)?;
            let id = self
                .graph
                .parameters()
                .constant(name)
                .ok_or_else(|| Error::TimeVaryingCovariance { parameter: name.clone() })?;
            ids.push(id);
        }
        let layout = Layout::new(graph);
        let mut blocks = Vec::with_capacity(ids.len());
        let mut unconstrained = Vec::new();
        // (row in the joint block, offset in H, size) of the parameters H has columns for
        let mut columns = Vec::new();
        let mut dim = 0;
        for (name, &id) in names.iter().zip(&ids) {
            let var = graph.variable(id);
            let k = var.domain.tangent_dim();
            blocks.push((dim, k));
            match layout.offsets.get(&id) {
                Some(&offset) => columns.push((dim, offset, k)),
                None if !var.fixed => unconstrained.push(name.clone()),
                None => {}
            }
            dim += k;
        }
        let mut covariance = DMatrix::zeros(dim, dim);
        let mut regularized = false;
        let n: usize = columns.iter().map(|c| c.2).sum();
        if n > 0 {
            let mut equations = NormalEquations::new();
            let system = equations.assemble(graph, &layout);
            let llt = match equations.factorize(&system, &DVector::zeros(layout.dim)) {
                Ok(llt) => llt,
                Err(_) => {
                    regularized = true;
                    let floor = MIN_SCALING * system.diagonal.max().max(f64::MIN_POSITIVE);
                    let damping = system.diagonal.map(|d| REGULARIZATION * d.max(floor));
                    equations.factorize(&system, &damping).map_err(|_| Error::CovarianceUnavailable {
                        what: format!("the joint covariance of {}", names.join(", ")),
                        reason: "the information matrix is not positive definite even when regularized".into(),
                    })?
                }
            };
            let mut rhs = Mat::<f64>::zeros(layout.dim, n);
            let mut c = 0;
            for &(_, offset, k) in &columns {
                for j in 0..k {
                    rhs[(offset + j, c + j)] = 1.0;
                }
                c += k;
            }
            llt.solve_in_place(rhs.as_mut());
            // column `ci + a` of the solution is H⁻¹ e for component a of the i-th parameter; its
            // rows at the j-th parameter's offset are the (j, i) block
            let mut ci = 0;
            for &(row_i, _, ki) in &columns {
                for &(row_j, offset_j, kj) in &columns {
                    for a in 0..ki {
                        for b in 0..kj {
                            covariance[(row_i + a, row_j + b)] = rhs[(offset_j + b, ci + a)];
                        }
                    }
                }
                ci += ki;
            }
            // the solve is symmetric up to rounding: make it exactly so
            covariance = (&covariance + covariance.transpose()) * 0.5;
        }
        Ok(JointCovariance { names: names.to_vec(), blocks, covariance, regularized, unconstrained })
    }
}
