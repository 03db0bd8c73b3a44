//! Interpolation kernels of time-varying parameters (see the module above for the math).

/// How a parameter depends on time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TimeDependency {
    Constant,
    /// Samples at 2·`bandwidth` Hz combined by the Lanczos kernel of size `a` (2a samples).
    LimitedBandwidth {
        bandwidth: f64,
        a: usize,
    },
    /// Samples every `spacing` seconds, linearly interpolated.
    LinearInterpolation {
        spacing: f64,
    },
}

/// `L(u) = sinc(u) sinc(u/a)` for |u| < a, else 0.
pub fn lanczos(u: f64, a: usize) -> f64 {
    let a = a as f64;
    if u == 0.0 {
        1.0
    } else if u.abs() >= a {
        0.0
    } else {
        let pu = std::f64::consts::PI * u;
        a * pu.sin() * (pu / a).sin() / (pu * pu)
    }
}

impl TimeDependency {
    /// Sample spacing Δ (s); `None` for a constant.
    pub fn spacing(&self) -> Option<f64> {
        match self {
            TimeDependency::Constant => None,
            TimeDependency::LimitedBandwidth { bandwidth, .. } => Some(0.5 / bandwidth),
            TimeDependency::LinearInterpolation { spacing } => Some(*spacing),
        }
    }

    /// (sample index, normalized weight) at the position `x` in sample units; zero weights
    /// are left out (at a sample time the value is that sample).
    pub fn weights(&self, x: f64) -> Vec<(i64, f64)> {
        let base = x.floor();
        let k0 = base as i64;
        if x == base && *self != TimeDependency::Constant {
            // at a sample time the value is that sample (sin(πk) is not exactly 0 in floating point)
            return vec![(k0, 1.0)];
        }
        let raw: Vec<(i64, f64)> = match self {
            TimeDependency::Constant => vec![(0, 1.0)],
            TimeDependency::LimitedBandwidth { a, .. } => {
                let a = *a as i64;
                (k0 - a + 1..=k0 + a).map(|k| (k, lanczos(x - k as f64, a as usize))).collect()
            }
            TimeDependency::LinearInterpolation { .. } => {
                let u = x - base;
                vec![(k0, 1.0 - u), (k0 + 1, u)]
            }
        };
        let raw: Vec<(i64, f64)> = raw.into_iter().filter(|(_, w)| *w != 0.0).collect();
        let sum: f64 = raw.iter().map(|(_, w)| w).sum();
        raw.into_iter().map(|(k, w)| (k, w / sum)).collect()
    }
}
