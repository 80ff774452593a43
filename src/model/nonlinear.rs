//! Settings of the nonlinear excavator model (docs/model.md §10): unilateral ground contact
//! with friction, chamber pressures with a cavitation floor and relief valves, end stops.
//! A run request with `"nonlinear": {}` integrates that model beside the linear one.

use super::bounds;
use crate::error::Checker;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Options of the nonlinear model; every field has a default, so `{}` is a complete request.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct NonlinearSettings {
    /// Coulomb friction coefficient μ between the track shoes and the ground (default 0.5);
    /// 0 removes every tangential force.
    #[serde(default = "default_mu")]
    #[schemars(transform = bounds::non_negative, range(max = 2.0))]
    pub friction_coefficient: f64,
    /// Tangential (sticking) stiffness of one track's contact [N/m]; default the track's
    /// vertical stiffness k_o.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(transform = bounds::positive)]
    pub tangential_stiffness_n_per_m: Option<f64>,
    /// Pressure of a chamber that holds no load at rest [Pa] (return-line back pressure,
    /// default 0.5 MPa); the loaded chamber of the same cylinder rises so that the static
    /// force is unchanged.
    #[serde(default = "default_base_pressure")]
    #[schemars(transform = bounds::non_negative, range(max = 5.0e6))]
    pub base_pressure_pa: f64,
    /// Port relief valves open above their settings (default true).
    #[serde(default = "yes")]
    pub relief: bool,
    /// A chamber cannot fall below its vapour pressure: a void opens instead (default true).
    #[serde(default = "yes")]
    pub cavitation: bool,
    /// Cylinder end stops (stiff contact at c_min and c_max, default true).
    #[serde(default = "yes")]
    pub end_stops: bool,
    /// Every viscous term: ground damping, cylinder friction (eq. 16), end-stop damping
    /// (default true; false for energy checks).
    #[serde(default = "yes")]
    pub dampers: bool,
    /// Relative tolerance of the BDF integration (default 1e-6); the cross-check runs the
    /// same integrator at 100 × tighter tolerances.
    #[serde(default = "default_rtol")]
    #[schemars(range(min = 1e-12, max = 1e-2))]
    pub rtol: f64,
    /// Absolute tolerance (default 1e-9; states are metres, radians, their rates and oil
    /// volumes in m³).
    #[serde(default = "default_atol")]
    #[schemars(range(min = 1e-15, max = 1e-3))]
    pub atol: f64,
}

fn default_mu() -> f64 {
    0.5
}
fn default_base_pressure() -> f64 {
    0.5e6
}
fn yes() -> bool {
    true
}
fn default_rtol() -> f64 {
    1e-6
}
fn default_atol() -> f64 {
    1e-9
}

impl Default for NonlinearSettings {
    fn default() -> Self {
        NonlinearSettings {
            friction_coefficient: default_mu(),
            tangential_stiffness_n_per_m: None,
            base_pressure_pa: default_base_pressure(),
            relief: true,
            cavitation: true,
            end_stops: true,
            dampers: true,
            rtol: default_rtol(),
            atol: default_atol(),
        }
    }
}

impl NonlinearSettings {
    /// Range checks of the settings alone (`at` = `/nonlinear`); what depends on the machine
    /// (a relief setting below a static pressure) is checked when the model is assembled.
    pub fn check(&self, at: &str, c: &mut Checker) {
        let mu = self.friction_coefficient;
        if c.non_negative(&format!("{at}/friction_coefficient"), mu) && mu > 2.0 {
            c.push(
                format!("{at}/friction_coefficient"),
                format!("must be at most 2 (rubber on concrete is about 1), got {mu}"),
            );
        }
        if let Some(k) = self.tangential_stiffness_n_per_m {
            if c.positive(&format!("{at}/tangential_stiffness_n_per_m"), k) && k > 1e13 {
                c.push(
                    format!("{at}/tangential_stiffness_n_per_m"),
                    format!("must be at most 1e13 N/m, got {k:e}"),
                );
            }
        }
        let pb = self.base_pressure_pa;
        if c.non_negative(&format!("{at}/base_pressure_pa"), pb) && pb > 5.0e6 {
            c.push(
                format!("{at}/base_pressure_pa"),
                format!("must be at most 5 MPa (a return-line back pressure), got {pb:e} Pa"),
            );
        }
        if c.positive(&format!("{at}/rtol"), self.rtol) && !(1e-12..=1e-2).contains(&self.rtol) {
            c.push(
                format!("{at}/rtol"),
                format!("must lie in [1e-12, 1e-2], got {:e}", self.rtol),
            );
        }
        if c.positive(&format!("{at}/atol"), self.atol) && !(1e-15..=1e-3).contains(&self.atol) {
            c.push(
                format!("{at}/atol"),
                format!("must lie in [1e-15, 1e-3], got {:e}", self.atol),
            );
        }
    }
}
