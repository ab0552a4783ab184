//! The checks of a setting that must be a finite number in a range: the one place the
//! "finite and > 0" rule of every configuration and parameter file is written (a NaN
//! fails every comparison, so `!(v > 0.0)` alone would let none through by accident and
//! `v <= 0.0` would let NaN through).

use thiserror::Error;

/// A setting that is not a finite number in its range.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("{name} = {value} must be finite and {range}")]
pub struct OutOfRange {
    /// The setting's name as its file spells it (e.g. `safety.fresh_wall_ms`).
    pub name: String,
    /// The value given.
    pub value: f64,
    /// The range it must be in (e.g. `> 0`).
    pub range: &'static str,
}

/// True for a finite number above zero.
pub fn is_positive(value: f64) -> bool {
    value.is_finite() && value > 0.0
}

/// True for a finite number at or above zero.
pub fn is_non_negative(value: f64) -> bool {
    value.is_finite() && value >= 0.0
}

/// `value` if it is finite and above zero, else [`OutOfRange`] naming `name`.
pub fn positive(name: impl Into<String>, value: f64) -> Result<f64, OutOfRange> {
    check(name, value, is_positive(value), "> 0")
}

/// `value` if it is finite and at or above zero, else [`OutOfRange`] naming `name`.
pub fn non_negative(name: impl Into<String>, value: f64) -> Result<f64, OutOfRange> {
    check(name, value, is_non_negative(value), "≥ 0")
}

fn check(
    name: impl Into<String>,
    value: f64,
    ok: bool,
    range: &'static str,
) -> Result<f64, OutOfRange> {
    if ok {
        Ok(value)
    } else {
        Err(OutOfRange {
            name: name.into(),
            value,
            range,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nan_infinity_zero_and_negatives_are_refused_by_name() {
        assert_eq!(positive("a", 2.5), Ok(2.5));
        for v in [0.0, -1.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let e = positive("safety.fresh_wall_ms", v).unwrap_err();
            assert_eq!(e.name, "safety.fresh_wall_ms");
            assert!(e.to_string().starts_with("safety.fresh_wall_ms = "), "{e}");
            assert!(e.to_string().ends_with("must be finite and > 0"), "{e}");
        }
        assert_eq!(non_negative("b", 0.0), Ok(0.0));
        for v in [-1e-9, f64::NAN, f64::INFINITY] {
            assert!(non_negative("b", v).is_err());
        }
    }
}
