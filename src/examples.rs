//! The embedded machines: the 16 t tracked excavator of docs/model.md §9 in the paper's
//! pose, at 80 °C and 90 °C. The data file `api/examples/excavator-16t.json` is the source of
//! truth (every number tagged [PUB]/[DER]/[EST]/[CAL] in its `provenance` map); a user can
//! copy and edit it.

use crate::model::oil::{Oil, OilGrade};
use crate::model::{Model, RunRequest};

/// The default machine's run request at 80 °C, as shipped.
pub const EXCAVATOR_16T_JSON: &str = include_str!("../api/examples/excavator-16t.json");

/// The names of the embedded examples.
pub fn names() -> Vec<&'static str> {
    vec!["excavator-16t-80c", "excavator-16t-90c"]
}

/// A complete run request for the default 16 t machine with ISO VG 46 oil at
/// `temperature_c` (paper: 80 and 90 °C), θ̇3(0) = −2 rad/s, default sampling and direct
/// settings. Only the oil differs between temperatures.
pub fn default_request(temperature_c: f64) -> RunRequest {
    // The embedded file is part of the program, not request data; a test parses it.
    let mut req = RunRequest::parse(EXCAVATOR_16T_JSON.as_bytes())
        .expect("api/examples/excavator-16t.json is a valid run request");
    if let Model::Excavator(m) = &mut req.model {
        m.oil = Oil::graded(OilGrade::Vg46, temperature_c);
    }
    req
}

/// An embedded example by name (see [`names`]).
pub fn by_name(name: &str) -> Option<RunRequest> {
    match name {
        "excavator-16t-80c" => Some(default_request(80.0)),
        "excavator-16t-90c" => Some(default_request(90.0)),
        _ => None,
    }
}
