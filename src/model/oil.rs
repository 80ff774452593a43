//! Oil properties from grade and temperature (docs/model.md §5, paper Table 1).
//!
//! The oil sets the two numbers the actuators need: the effective bulk modulus E_u (eq. 12)
//! and the dynamic viscosity η (eq. 16). A model gives them directly, or an ISO VG grade
//! (or ν40/ν100) and a temperature from which they are derived:
//!
//! - kinematic viscosity by Walther / ASTM D341, `log10 log10(ν + 0.7) = A − B log10(T/K)`,
//!   through the grade's ν40 and ν100;
//! - density by linear thermal expansion, ρ = 875 [1 − 6.5·10⁻⁴ (T − 15 °C)] kg/m³;
//! - E_u = 1.4·10⁹ exp(−0.01542 (T − 80 °C)) Pa, the exponential through the paper's two
//!   points (1.4·10⁹ Pa at 80 °C, 1.2·10⁹ Pa at 90 °C), valid 60 - 100 °C only.

use super::bounds;
use crate::error::{Checker, Violation};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Density at 15 °C [kg/m³] of the mineral oil (docs/model.md §9.2).
pub const DENSITY_15C_KG_M3: f64 = 875.0;
/// Linear thermal expansion coefficient of the density [1/K].
pub const DENSITY_EXPANSION_PER_K: f64 = 6.5e-4;
/// E_u at the reference temperature [Pa] (paper Table 1, 80 °C).
pub const BULK_MODULUS_REF_PA: f64 = 1.4e9;
/// Reference temperature of the E_u law [°C].
pub const BULK_MODULUS_REF_C: f64 = 80.0;
/// Exponential decay of E_u [1/K]: ln(1.4/1.2)/10 (paper Table 1, 80 and 90 °C).
pub const BULK_MODULUS_DECAY_PER_K: f64 = 0.01542;
/// Validity range of the E_u law [°C]: outside it, E_u must be given directly.
pub const BULK_MODULUS_RANGE_C: (f64, f64) = (60.0, 100.0);

/// ISO viscosity grades with VI 100 (ν100 by ASTM D2270), [EST] for an unnamed oil.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub enum OilGrade {
    /// ν40 = 32 cSt, ν100 = 5.43 cSt.
    #[serde(rename = "VG32")]
    Vg32,
    /// ν40 = 46 cSt, ν100 = 6.78 cSt (the default machine's oil).
    #[serde(rename = "VG46")]
    Vg46,
    /// ν40 = 68 cSt, ν100 = 8.77 cSt.
    #[serde(rename = "VG68")]
    Vg68,
}

impl OilGrade {
    /// (ν40, ν100) in cSt.
    pub fn viscosities_cst(self) -> (f64, f64) {
        match self {
            OilGrade::Vg32 => (32.0, 5.43),
            OilGrade::Vg46 => (46.0, 6.78),
            OilGrade::Vg68 => (68.0, 8.77),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            OilGrade::Vg32 => "ISO VG 32",
            OilGrade::Vg46 => "ISO VG 46",
            OilGrade::Vg68 => "ISO VG 68",
        }
    }
}

/// The hydraulic oil. Either `bulk_modulus_pa` and `viscosity_pa_s` directly, or a
/// `temperature_c` with a `grade` (or a custom `nu40_cst` + `nu100_cst`) from which they are
/// derived; a directly given number always wins over the derived one.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Oil {
    /// ISO VG grade (VI 100).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grade: Option<OilGrade>,
    /// Custom kinematic viscosity at 40 °C [cSt] (with `nu100_cst`, instead of `grade`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(transform = bounds::positive)]
    pub nu40_cst: Option<f64>,
    /// Custom kinematic viscosity at 100 °C [cSt].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(transform = bounds::positive)]
    pub nu100_cst: Option<f64>,
    /// Oil temperature [°C]; 60 to 100 °C unless `bulk_modulus_pa` is given (the validity range
    /// of the bulk-modulus law).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(transform = bounds::finite)]
    pub temperature_c: Option<f64>,
    /// Effective bulk modulus E_u [Pa], given directly (eq. 12).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(transform = bounds::positive)]
    pub bulk_modulus_pa: Option<f64>,
    /// Dynamic viscosity η [Pa·s], given directly (eq. 16).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(transform = bounds::positive)]
    pub viscosity_pa_s: Option<f64>,
}

/// E_u and η as used by a run, with their provenance.
#[derive(Debug, Clone, PartialEq)]
pub struct ResolvedOil {
    pub bulk_modulus_pa: f64,
    pub viscosity_pa_s: f64,
    pub temperature_c: Option<f64>,
    /// Density [kg/m³] when η was derived from a kinematic viscosity.
    pub density_kg_m3: Option<f64>,
    /// Where E_u came from.
    pub bulk_modulus_source: String,
    /// Where η came from.
    pub viscosity_source: String,
    /// Both, for the run's report.
    pub source: String,
}

/// Walther / ASTM D341 constants (A, B) through (40 °C, ν40) and (100 °C, ν100).
pub fn walther_constants(nu40_cst: f64, nu100_cst: f64) -> (f64, f64) {
    let w = |nu: f64| (nu + 0.7).log10().log10();
    let (t40, t100) = ((40.0 + 273.15f64).log10(), (100.0 + 273.15f64).log10());
    let b = (w(nu40_cst) - w(nu100_cst)) / (t100 - t40);
    (w(nu40_cst) + b * t40, b)
}

/// Kinematic viscosity [cSt] at `t_c` by Walther / ASTM D341.
pub fn kinematic_viscosity_cst(nu40_cst: f64, nu100_cst: f64, t_c: f64) -> f64 {
    let (a, b) = walther_constants(nu40_cst, nu100_cst);
    10f64.powf(10f64.powf(a - b * (t_c + 273.15).log10())) - 0.7
}

/// Density [kg/m³] at `t_c`: ρ = 875 [1 − 6.5·10⁻⁴ (T − 15)].
pub fn density_kg_m3(t_c: f64) -> f64 {
    DENSITY_15C_KG_M3 * (1.0 - DENSITY_EXPANSION_PER_K * (t_c - 15.0))
}

/// Effective bulk modulus [Pa] at `t_c`: 1.4·10⁹ exp(−0.01542 (T − 80)) (Table 1 fit).
/// Valid in [`BULK_MODULUS_RANGE_C`] only; the caller checks the range.
pub fn bulk_modulus_pa(t_c: f64) -> f64 {
    BULK_MODULUS_REF_PA * (-BULK_MODULUS_DECAY_PER_K * (t_c - BULK_MODULUS_REF_C)).exp()
}

impl Oil {
    /// ISO VG oil of `grade` at `temperature_c`, nothing given directly.
    pub fn graded(grade: OilGrade, temperature_c: f64) -> Oil {
        Oil {
            grade: Some(grade),
            temperature_c: Some(temperature_c),
            ..Oil::default()
        }
    }

    /// Validate and derive E_u and η. `at` is the pointer of the oil object.
    pub fn resolve(&self, at: &str) -> Result<ResolvedOil, Vec<Violation>> {
        let mut c = Checker::default();
        let p = |f: &str| format!("{at}/{f}");
        let t = self
            .temperature_c
            .filter(|t| c.finite(&p("temperature_c"), *t));
        let nu = match (self.grade, self.nu40_cst, self.nu100_cst) {
            (Some(g), None, None) => Some((g.viscosities_cst(), g.name().to_string())),
            (None, Some(a), Some(b)) => {
                let ok = c.positive(&p("nu40_cst"), a) & c.positive(&p("nu100_cst"), b);
                if ok && a <= b {
                    c.push(
                        p("nu100_cst"),
                        format!("must be below nu40_cst = {a} cSt (viscosity falls with temperature), got {b}"),
                    );
                }
                (ok && a > b).then(|| ((a, b), format!("oil with ν40 = {a} cSt, ν100 = {b} cSt")))
            }
            (None, None, None) => None,
            (Some(_), _, _) => {
                c.push(
                    p("grade"),
                    "give either a grade or a custom nu40_cst and nu100_cst, not both",
                );
                None
            }
            (None, a, _) => {
                let missing = if a.is_some() { "nu100_cst" } else { "nu40_cst" };
                c.push(p(missing), "a custom oil needs both nu40_cst and nu100_cst");
                None
            }
        };
        let viscosity = match (self.viscosity_pa_s, &nu, t) {
            (Some(v), _, _) => c
                .positive(&p("viscosity_pa_s"), v)
                .then(|| (v, None, "η given".to_string())),
            (None, Some(((n40, n100), name)), Some(t)) => {
                let nu_cst = kinematic_viscosity_cst(*n40, *n100, t);
                let rho = density_kg_m3(t);
                let (a, b) = walther_constants(*n40, *n100);
                Some((
                    nu_cst * 1e-6 * rho,
                    Some(rho),
                    format!(
                        "η = ν·ρ, {name} at {t} °C: ν = {nu_cst:.3} cSt by Walther/ASTM D341 \
                         (A = {a:.5}, B = {b:.5}), ρ = 875[1 − 6.5e-4(T − 15)] = {rho:.1} kg/m³"
                    ),
                ))
            }
            (None, _, _) => {
                if c.is_empty() {
                    c.push(
                        at,
                        "give viscosity_pa_s, or a temperature_c with a grade (or nu40_cst and nu100_cst)",
                    );
                }
                None
            }
        };
        let bulk = match (self.bulk_modulus_pa, t) {
            (Some(e), _) => c
                .positive(&p("bulk_modulus_pa"), e)
                .then(|| (e, "E_u given".to_string())),
            (None, Some(t)) => {
                let (lo, hi) = BULK_MODULUS_RANGE_C;
                if (lo..=hi).contains(&t) {
                    Some((
                        bulk_modulus_pa(t),
                        format!(
                            "E_u = 1.4e9·exp(−0.01542(T − 80)) Pa at {t} °C (fit through paper Table 1, valid {lo}-{hi} °C)"
                        ),
                    ))
                } else {
                    c.push(
                        p("temperature_c"),
                        format!(
                            "{t} °C lies outside {lo}-{hi} °C, the validity range of the bulk-modulus law; give bulk_modulus_pa directly"
                        ),
                    );
                    None
                }
            }
            (None, None) => {
                if self.temperature_c.is_none() {
                    c.push(
                        at,
                        "give bulk_modulus_pa, or a temperature_c to derive it from",
                    );
                }
                None
            }
        };
        match (viscosity, bulk) {
            (Some((eta, rho, s_eta)), Some((e, s_e))) if c.is_empty() => Ok(ResolvedOil {
                bulk_modulus_pa: e,
                viscosity_pa_s: eta,
                temperature_c: t,
                density_kg_m3: rho,
                source: format!("{s_e}; {s_eta}"),
                bulk_modulus_source: s_e,
                viscosity_source: s_eta,
            }),
            _ => Err(c.violations),
        }
    }
}
