//! R^n: `x ⊞ δ = x + δ`, `y ⊟ x = y − x`. Composition is addition, the inverse is negation.

use super::Scalar;

pub fn plus<T: Scalar>(x: &[T], delta: &[T]) -> Vec<T> {
    x.iter().zip(delta).map(|(&a, &b)| a + b).collect()
}

pub fn minus<T: Scalar>(y: &[T], x: &[T]) -> Vec<T> {
    y.iter().zip(x).map(|(&a, &b)| a - b).collect()
}
