//! Cylinder chambers with closed valves (docs/model.md §10): each chamber holds its oil, so
//! its pressure follows its volume, dp = −E_u dV / V; below the vapour pressure a void
//! opens instead (cavitation), and above the port relief setting oil leaves through the
//! valve (which dissipates energy).
//!
//! State per chamber: s = ln(m / V_0), m the oil's volume at zero gauge pressure and V_0 the
//! chamber volume at rest. Then p = E_u (s − ln(V / V_0)) exactly integrates dp = −E_u dV/V
//! (so its linearization is the paper's eq. 12 at any pressure), the void of cavitation is
//! V > m (p held at the floor until the piston has moved back), and relief flow Q changes
//! the oil content as ṡ = −Q / V.

use crate::assembly::kinematics::Scalar;

/// The vapour-pressure floor of a cavitating chamber [Pa, gauge]: oil's vapour pressure is
/// a few kPa absolute, and the 0.1 MPa of atmosphere is neglected beside the 10-35 MPa at
/// stake.
pub const CAVITATION_FLOOR_PA: f64 = 0.0;

/// Piston speed at which a port relief valve passes its rated flow [m/s]: the valve is
/// sized to the chamber it protects.
pub const RELIEF_RATED_PISTON_SPEED_M_S: f64 = 1.0;

/// Pressure rise above the setting at the rated flow, as a fraction of the setting (the
/// valve's override): the pressure-flow slope is rated flow / (override × setting).
pub const RELIEF_OVERRIDE_FRACTION: f64 = 0.1;

/// One chamber's fixed data.
#[derive(Debug, Clone, PartialEq)]
pub struct ChamberLaw {
    /// e.g. `boom head`.
    pub name: String,
    /// Effective bulk modulus E_u [Pa].
    pub bulk_modulus_pa: f64,
    /// Chamber volume at rest V_0 [m³].
    pub rest_volume_m3: f64,
    /// Pressure at rest [Pa].
    pub rest_pressure_pa: f64,
    /// Relief setting [Pa]; None when relief is switched off.
    pub relief_pa: Option<f64>,
    /// Relief pressure-flow slope G [m³/(s·Pa)].
    pub relief_gain: f64,
    /// Whether the cavitation floor applies.
    pub cavitation: bool,
}

impl ChamberLaw {
    /// The state at rest: s_0 = p_0 / E_u.
    pub fn rest_state(&self) -> f64 {
        self.rest_pressure_pa / self.bulk_modulus_pa
    }

    /// Pressure at oil content s and chamber volume v.
    pub fn pressure<D: Scalar>(&self, s: D, v: D) -> D {
        let p = (s - (v * (1.0 / self.rest_volume_m3)).ln()) * self.bulk_modulus_pa;
        if self.cavitation && p.re() < CAVITATION_FLOOR_PA {
            D::from(CAVITATION_FLOOR_PA)
        } else {
            p
        }
    }

    /// Flow out through the relief valve at pressure p [m³/s].
    pub fn relief_flow<D: Scalar>(&self, p: D) -> D {
        match self.relief_pa {
            Some(set) if p.re() > set => (p - set) * self.relief_gain,
            _ => D::from(0.0),
        }
    }

    /// The pressure-flow slope of a valve of setting `p_set` guarding a chamber of piston
    /// area `area_m2` × `count` cylinders.
    pub fn relief_gain_for(area_m2: f64, count: f64, p_set: f64) -> f64 {
        count * area_m2 * RELIEF_RATED_PISTON_SPEED_M_S / (RELIEF_OVERRIDE_FRACTION * p_set)
    }

    /// Energy stored in the compressed oil [J]: U = −∫ p dV from the oil's unstressed volume
    /// m at fixed oil content, E (V ln(V/m) − V + m) while the oil fills the chamber; 0 once a
    /// void has opened (the floor is taken as 0 there).
    pub fn energy(&self, s: f64, v: f64) -> f64 {
        let e = self.bulk_modulus_pa;
        let m = self.rest_volume_m3 * s.exp();
        if self.cavitation && v >= m {
            0.0
        } else {
            e * (v * (v / m).ln() - v + m)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn law() -> ChamberLaw {
        ChamberLaw {
            name: "test".into(),
            bulk_modulus_pa: 1.4e9,
            rest_volume_m3: 0.01,
            rest_pressure_pa: 10e6,
            relief_pa: Some(34.3e6),
            relief_gain: 1e-9,
            cavitation: true,
        }
    }

    #[test]
    fn rest_pressure_and_the_papers_stiffness() {
        let c = law();
        let s0 = c.rest_state();
        assert!((c.pressure(s0, 0.01) - 10e6).abs() < 1e-6);
        // dp/dV = −E/V at any pressure (eq. 12's chamber stiffness).
        let dv = 1e-9;
        let slope = (c.pressure(s0, 0.01 + dv) - c.pressure(s0, 0.01 - dv)) / (2.0 * dv);
        assert!((slope + 1.4e9 / 0.01).abs() < 1e-4 * 1.4e11, "{slope}");
    }

    #[test]
    fn a_void_holds_the_floor_until_refilled() {
        let c = law();
        let s0 = c.rest_state();
        let m = 0.01 * s0.exp();
        assert_eq!(c.pressure(s0, m * 1.01), CAVITATION_FLOOR_PA);
        assert!(c.pressure(s0, m * 0.999) > 0.0);
        // Energy is continuous where the void opens and p = −dU/dV on the filled side.
        assert!((c.energy(s0, m * (1.0 - 1e-12)) - c.energy(s0, m)).abs() < 1e-3);
        let (v, dv) = (0.0099, 1e-10);
        let p = -(c.energy(s0, v + dv) - c.energy(s0, v - dv)) / (2.0 * dv);
        assert!(
            (p - c.pressure(s0, v)).abs() < 1e-4 * c.pressure(s0, v),
            "{p}"
        );
    }

    #[test]
    fn relief_opens_above_its_setting_only() {
        let c = law();
        assert_eq!(c.relief_flow(34.0e6), 0.0);
        assert!((c.relief_flow(35.3e6) - 1e-3).abs() < 1e-12);
    }
}
