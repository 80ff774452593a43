//! The embedded machines. PLACEHOLDER — issue 2.

use crate::model::RunRequest;

/// The names of the embedded examples.
pub fn names() -> Vec<&'static str> {
    vec!["excavator-16t-80c", "excavator-16t-90c"]
}

/// A complete run request for the default 16 t machine at the given oil temperature.
pub fn default_request(temperature_c: f64) -> RunRequest {
    let _ = temperature_c;
    todo!("issue 2")
}

/// An embedded example by name.
pub fn by_name(name: &str) -> Option<RunRequest> {
    match name {
        "excavator-16t-80c" => Some(default_request(80.0)),
        "excavator-16t-90c" => Some(default_request(90.0)),
        _ => None,
    }
}
