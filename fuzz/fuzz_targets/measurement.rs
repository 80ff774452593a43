//! Measured runs, both ways in: the JSON body of `POST /v1/measurements`
//! (`PreparedMeasurement::parse`: `series` or `csv`, `model` or `machine`, sensor geometry)
//! and the file `excavator-dyn measure` reads (a JSON series object when it starts with `{`,
//! CSV otherwise, then `PreparedMeasurement::new` with the embedded machine), plus
//! `parse_csv` on the raw text. Nothing is reconstructed or simulated. Never panics;
//! refusals are well-formed; an accepted series is finite, increasing and rectangular.
#![no_main]

use excavator_dyn::error::{InputError, Violation};
use excavator_dyn::measure::{
    check_series, parse_csv, PreparedMeasurement, SensorGeometry, Series,
};
use excavator_dyn::model::request::parse_json;
use excavator_dyn_fuzz::{check_measurement, check_refusal, limits};
use libfuzzer_sys::fuzz_target;
use std::collections::BTreeMap;

/// The CLI's reading of a measurement file (src/cli.rs, `measure_request`).
fn cli_series(bytes: &[u8]) -> Result<Series, InputError> {
    let text = String::from_utf8_lossy(bytes);
    if text.trim_start().starts_with('{') {
        let mut cols: BTreeMap<String, Vec<f64>> = parse_json(bytes)?;
        let t = cols.remove("t").ok_or_else(|| {
            InputError::Invalid(vec![Violation::new(
                "/t",
                "a time column `t` [s] is required",
            )])
        })?;
        check_series(Series { t, channels: cols }, "")
    } else {
        parse_csv(&text)
    }
}

fuzz_target!(|data: &[u8]| {
    let limits = limits();
    // The HTTP body.
    match PreparedMeasurement::parse(data, &limits) {
        Ok(m) => check_measurement(&m, &limits),
        Err(e) => check_refusal(&e),
    }
    // The CLI's file.
    match cli_series(data) {
        Ok(series) => {
            excavator_dyn_fuzz::check_series(&series);
            match PreparedMeasurement::new(
                series,
                None,
                None,
                SensorGeometry::default(),
                false,
                &limits,
            ) {
                Ok(m) => check_measurement(&m, &limits),
                Err(e) => check_refusal(&e),
            }
        }
        Err(e) => check_refusal(&e),
    }
    // CSV text whatever it starts with.
    match parse_csv(&String::from_utf8_lossy(data)) {
        Ok(series) => excavator_dyn_fuzz::check_series(&series),
        Err(e) => check_refusal(&e),
    }
});
