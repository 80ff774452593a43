//! Input errors as values with a path: every violation names the JSON pointer (RFC 6901)
//! of the offending field and says why. Transport turns them into RFC 9457 problem
//! documents; numerics never format HTTP.

use serde::Serialize;

/// One violated rule: where (JSON pointer into the request) and why.
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct Violation {
    /// RFC 6901 JSON pointer into the request document, e.g. `/model/members/2/mass_kg`.
    pub pointer: String,
    /// What is wrong, with the offending value where there is one.
    pub detail: String,
}

impl Violation {
    pub fn new(pointer: impl Into<String>, detail: impl Into<String>) -> Self {
        Violation {
            pointer: pointer.into(),
            detail: detail.into(),
        }
    }
}

/// Why a request was refused before any computation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InputError {
    /// The body is not JSON at all (or not UTF-8): 400.
    #[error("malformed JSON at line {line}, column {column}: {message}")]
    Malformed {
        line: usize,
        column: usize,
        message: String,
    },
    /// JSON, but not of the request's shape (unknown field, wrong type, missing field): 422.
    #[error("the request does not match the schema")]
    Schema(Vec<Violation>),
    /// Of the right shape, but physically or numerically invalid: 422.
    #[error("the request is not physically valid")]
    Invalid(Vec<Violation>),
    /// A published limit is exceeded (samples, DOFs, duration …): 422, naming the limit.
    #[error("a limit is exceeded")]
    Limit(Vec<Violation>),
    /// The run's estimated memory or time exceeds its limit (`crate::budget::admit`):
    /// 422, with the estimate.
    #[error("the run's estimated cost exceeds a limit")]
    Cost {
        violations: Vec<Violation>,
        estimate: Box<crate::budget::Estimate>,
    },
}

impl InputError {
    /// The violations, whatever the class.
    pub fn violations(&self) -> Vec<Violation> {
        match self {
            InputError::Malformed {
                line,
                column,
                message,
            } => vec![Violation::new(
                "",
                format!("line {line}, column {column}: {message}"),
            )],
            InputError::Schema(v) | InputError::Invalid(v) | InputError::Limit(v) => v.clone(),
            InputError::Cost { violations, .. } => violations.clone(),
        }
    }
}

/// The plausible range of every number a request gives, in its SI unit: no physical
/// quantity of a machine (masses, lengths, stiffnesses, pressures, times, initial
/// conditions, matrix entries) lies beyond 10¹² in magnitude, and no strictly positive one
/// below 10⁻¹⁵. Values outside would be accepted as numbers and then fail in the numerics
/// part-way through a stream (overflow, steps too small); they are refused up front.
pub const MAX_MAGNITUDE: f64 = 1e12;
/// See [`MAX_MAGNITUDE`].
pub const MIN_POSITIVE: f64 = 1e-15;

/// Collects violations while validating; `pointer` helpers keep paths consistent.
#[derive(Debug, Default)]
pub struct Checker {
    pub violations: Vec<Violation>,
}

impl Checker {
    pub fn push(&mut self, pointer: impl Into<String>, detail: impl Into<String>) {
        self.violations.push(Violation::new(pointer, detail));
    }

    /// A finite number of plausible magnitude: |v| ≤ [`MAX_MAGNITUDE`].
    pub fn finite(&mut self, pointer: &str, v: f64) -> bool {
        if !v.is_finite() {
            self.push(pointer, format!("must be a finite number, got {v}"));
            false
        } else if v.abs() > MAX_MAGNITUDE {
            self.push(
                pointer,
                format!(
                    "must be of plausible magnitude, at most {MAX_MAGNITUDE:e} (SI units), got {v:e}"
                ),
            );
            false
        } else {
            true
        }
    }

    /// A strictly positive number of plausible magnitude: [`MIN_POSITIVE`] ≤ v ≤
    /// [`MAX_MAGNITUDE`].
    pub fn positive(&mut self, pointer: &str, v: f64) -> bool {
        if !self.finite(pointer, v) {
            return false;
        }
        if v >= MIN_POSITIVE {
            true
        } else if v > 0.0 {
            self.push(
                pointer,
                format!("must be positive and at least {MIN_POSITIVE:e} (SI units), got {v}"),
            );
            false
        } else {
            self.push(pointer, format!("must be positive, got {}", echo(v)));
            false
        }
    }

    /// A finite, non-negative number.
    pub fn non_negative(&mut self, pointer: &str, v: f64) -> bool {
        if !self.finite(pointer, v) {
            return false;
        }
        if v >= 0.0 {
            true
        } else {
            self.push(pointer, format!("must not be negative, got {}", echo(v)));
            false
        }
    }

    pub fn is_empty(&self) -> bool {
        self.violations.is_empty()
    }

    pub fn into_result(self) -> Result<(), Vec<Violation>> {
        if self.violations.is_empty() {
            Ok(())
        } else {
            Err(self.violations)
        }
    }
}

/// A computed number for a person: four significant digits, plain between 10⁻⁴ and 10⁶,
/// otherwise as mantissa and exponent (`-1.0`, `0.005`, `1.235e-7`, `3.4e12`).
pub fn human(x: f64) -> String {
    if !x.is_finite() {
        return x.to_string();
    }
    if x == 0.0 {
        return "0.0".into();
    }
    let a = x.abs();
    if (1e-4..1e6).contains(&a) {
        let decimals = (3 - a.log10().floor() as i32).max(0) as usize;
        let s = format!("{x:.decimals$}");
        let t = if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.')
        } else {
            &s
        };
        if t.contains('.') {
            t.to_string()
        } else {
            format!("{t}.0")
        }
    } else {
        let s = format!("{x:.3e}");
        let (m, e) = s.split_once('e').unwrap_or((&s, "0"));
        let m = if m.contains('.') {
            m.trim_end_matches('0').trim_end_matches('.')
        } else {
            m
        };
        format!("{m}e{e}")
    }
}

/// A number a request gave, echoed exactly but never as hundreds of digits: as written
/// between 10⁻⁴ and 10⁶, otherwise in exponent form (`1e-15`, `-1e300`).
pub fn echo(x: f64) -> String {
    if x == 0.0 || !x.is_finite() || (1e-4..1e6).contains(&x.abs()) {
        x.to_string()
    } else {
        format!("{x:e}")
    }
}

/// Escape one reference token for a JSON pointer (RFC 6901 §3: `~` → `~0`, `/` → `~1`).
pub fn pointer_token(token: &str) -> String {
    token.replace('~', "~0").replace('/', "~1")
}

#[cfg(test)]
mod tests {
    use super::{echo, human};

    #[test]
    fn numbers_for_people() {
        assert_eq!(human(-1.0), "-1.0");
        assert_eq!(human(-1.000000000000002), "-1.0");
        assert_eq!(human(0.005), "0.005");
        assert_eq!(human(1234.5678), "1235.0");
        assert_eq!(human(2.345678e-7), "2.346e-7");
        assert_eq!(human(3.4e12), "3.4e12");
        assert_eq!(human(1e12), "1e12");
        assert_eq!(human(0.0), "0.0");
        assert_eq!(echo(-3.0), "-3");
        assert_eq!(echo(0.01), "0.01");
        assert_eq!(echo(1e-15), "1e-15");
        assert_eq!(echo(-1e300), "-1e300");
    }
}
