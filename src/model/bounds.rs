//! The request's numbers as the schema states them, and as validation reads them.
//!
//! - Schema transforms (`#[schemars(transform = bounds::positive)]`) that write the bounds
//!   [`Checker`](crate::error::Checker) enforces into the published schema: `finite` is
//!   |v| ≤ [`MAX_MAGNITUDE`], `positive` is [`MIN_POSITIVE`] ≤ v ≤ [`MAX_MAGNITUDE`],
//!   `non_negative` is 0 ≤ v ≤ [`MAX_MAGNITUDE`]. They apply to a number, and to the numbers
//!   inside an array, a map or a nullable, so one attribute covers `[f64; 2]` or
//!   `BTreeMap<String, f64>`; a field's own tighter `range(...)` is kept.
//! - Whole numbers: JSON Schema's `integer` is any number with a zero fractional part (`2.0`
//!   is one), while serde takes only the digits without a point. [`whole`] and
//!   [`whole_vec`] read both, so that a value the schema calls an integer is read as one.

use crate::error::{MAX_MAGNITUDE, MIN_POSITIVE};
use schemars::Schema;
use serde::de::{Error, SeqAccess, Visitor};
use serde::Deserializer;
use serde_json::Value;
use std::fmt;
use std::marker::PhantomData;

/// Apply `f` to every number schema at or below `schema` (through `properties`, `items`,
/// `additionalProperties` and inline `anyOf`/`oneOf` branches; not through references).
fn on_numbers(schema: &mut Value, f: &dyn Fn(&mut serde_json::Map<String, Value>)) {
    let Some(obj) = schema.as_object_mut() else {
        return;
    };
    let is_number = match obj.get("type") {
        Some(Value::String(t)) => t == "number" || t == "integer",
        Some(Value::Array(ts)) => ts.iter().any(|t| t == "number" || t == "integer"),
        _ => false,
    };
    if is_number {
        f(obj);
    }
    for key in ["items", "additionalProperties"] {
        if let Some(sub) = obj.get_mut(key) {
            on_numbers(sub, f);
        }
    }
    if let Some(Value::Object(props)) = obj.get_mut("properties") {
        for sub in props.values_mut() {
            on_numbers(sub, f);
        }
    }
    for key in ["anyOf", "oneOf"] {
        if let Some(Value::Array(branches)) = obj.get_mut(key) {
            for b in branches {
                on_numbers(b, f);
            }
        }
    }
}

/// Narrow the numbers' ranges to [lo, hi]; a tighter bound already there (`range(...)`,
/// applied before any transform) is kept.
fn bound(schema: &mut Schema, lo: f64, hi: f64) {
    let mut v = Value::from(std::mem::take(schema));
    on_numbers(&mut v, &|o| {
        for (inclusive, exclusive, limit, tighter) in [
            (
                "minimum",
                "exclusiveMinimum",
                lo,
                f64::max as fn(f64, f64) -> f64,
            ),
            ("maximum", "exclusiveMaximum", hi, f64::min),
        ] {
            let get = |k: &str| o.get(k).and_then(Value::as_f64);
            let (ex, inc) = (get(exclusive), get(inclusive));
            match ex {
                // An exclusive bound at least as tight as the limit: it stays, alone.
                Some(e) if tighter(e, limit) == e && e != limit => {}
                _ => {
                    o.remove(exclusive);
                    let b = inc.map_or(limit, |b| tighter(b, limit));
                    // 0, not 0.0: as schemars writes a bound of its own.
                    let b = if b == 0.0 { Value::from(0) } else { b.into() };
                    o.insert(inclusive.into(), b);
                }
            }
        }
    });
    *schema = Schema::try_from(v).expect("a schema stays an object");
}

/// A number of plausible SI magnitude: |v| ≤ 10¹² ([`Checker::finite`](crate::error::Checker::finite)).
pub fn finite(schema: &mut Schema) {
    bound(schema, -MAX_MAGNITUDE, MAX_MAGNITUDE);
}

/// A strictly positive number: 10⁻¹⁵ ≤ v ≤ 10¹² ([`Checker::positive`](crate::error::Checker::positive)).
pub fn positive(schema: &mut Schema) {
    bound(schema, MIN_POSITIVE, MAX_MAGNITUDE);
}

/// A non-negative number: 0 ≤ v ≤ 10¹² ([`Checker::non_negative`](crate::error::Checker::non_negative)).
pub fn non_negative(schema: &mut Schema) {
    bound(schema, 0.0, MAX_MAGNITUDE);
}

struct Whole<T>(PhantomData<T>);

impl<T: TryFrom<u64>> Visitor<'_> for Whole<T> {
    type Value = T;
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a whole number, at least 0 and in range")
    }
    fn visit_u64<E: Error>(self, v: u64) -> Result<T, E> {
        T::try_from(v).map_err(|_| E::invalid_value(serde::de::Unexpected::Unsigned(v), &self))
    }
    fn visit_i64<E: Error>(self, v: i64) -> Result<T, E> {
        u64::try_from(v)
            .map_err(|_| E::invalid_value(serde::de::Unexpected::Signed(v), &self))
            .and_then(|v| self.visit_u64(v))
    }
    fn visit_f64<E: Error>(self, v: f64) -> Result<T, E> {
        // 2^64 itself is not a u64; every smaller whole f64 is.
        if v.fract() == 0.0 && (0.0..18_446_744_073_709_551_616.0).contains(&v) {
            self.visit_u64(v as u64)
        } else {
            Err(E::invalid_value(serde::de::Unexpected::Float(v), &self))
        }
    }
}

/// `deserialize_with` for a whole number (`u32`, `usize`): `3` or `3.0`, not `3.5` or `-1`.
pub fn whole<'de, D: Deserializer<'de>, T: TryFrom<u64>>(d: D) -> Result<T, D::Error> {
    d.deserialize_any(Whole(PhantomData))
}

/// `deserialize_with` for an array of whole numbers (see [`whole`]).
pub fn whole_vec<'de, D: Deserializer<'de>, T: TryFrom<u64>>(d: D) -> Result<Vec<T>, D::Error> {
    struct Seq<T>(PhantomData<T>);
    impl<'de, T: TryFrom<u64>> Visitor<'de> for Seq<T> {
        type Value = Vec<T>;
        fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
            f.write_str("an array of whole numbers")
        }
        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Vec<T>, A::Error> {
            struct One<T>(PhantomData<T>);
            impl<'de, T: TryFrom<u64>> serde::de::DeserializeSeed<'de> for One<T> {
                type Value = T;
                fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<T, D::Error> {
                    whole(d)
                }
            }
            let mut out = Vec::with_capacity(seq.size_hint().unwrap_or(0).min(1 << 16));
            while let Some(v) = seq.next_element_seed(One(PhantomData))? {
                out.push(v);
            }
            Ok(out)
        }
    }
    d.deserialize_seq(Seq(PhantomData))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(serde::Deserialize)]
    struct W {
        #[serde(deserialize_with = "whole")]
        n: u32,
        #[serde(deserialize_with = "whole_vec")]
        v: Vec<usize>,
    }

    #[test]
    fn whole_numbers_with_or_without_a_point() {
        let w: W = serde_json::from_str(r#"{"n": 3.0, "v": [0, 2.0, 1e3]}"#).unwrap();
        assert_eq!((w.n, w.v), (3, vec![0, 2, 1000]));
        for bad in [
            r#"{"n": 3.5, "v": []}"#,
            r#"{"n": -1, "v": []}"#,
            r#"{"n": 4294967296, "v": []}"#,
            r#"{"n": 1, "v": [0.5]}"#,
            r#"{"n": 1, "v": [-0.0e0, -1]}"#,
            r#"{"n": "1", "v": []}"#,
        ] {
            assert!(serde_json::from_str::<W>(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn bounds_reach_numbers_inside_arrays_maps_and_nullables() {
        let mut s = schemars::json_schema!({
            "type": "object",
            "additionalProperties": {"type": "array", "items": {"type": ["number", "null"], "exclusiveMinimum": 0}}
        });
        positive(&mut s);
        let inner = &s.as_value()["additionalProperties"]["items"];
        assert_eq!(inner["minimum"], MIN_POSITIVE);
        assert_eq!(inner["maximum"], MAX_MAGNITUDE);
        assert!(inner.get("exclusiveMinimum").is_none());

        // A tighter range of the field's own stays.
        let mut s =
            schemars::json_schema!({"type": "number", "maximum": 0.1, "exclusiveMinimum": 1.0});
        positive(&mut s);
        assert_eq!(s.get("maximum"), Some(&Value::from(0.1)));
        assert_eq!(s.get("exclusiveMinimum"), Some(&Value::from(1.0)));
        assert!(s.get("minimum").is_none());
    }
}
