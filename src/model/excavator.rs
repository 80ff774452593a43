//! The excavator description (docs/model.md §1-6): members L1…L5 (eq. 1), actuators (eq. 2),
//! support base (eqs. 11, 14), oil (Table 1), pose and the readings the paper leaves open.
//!
//! SI units throughout, angles in degrees; every field name carries its unit. Points are
//! (x, z) pairs in the owning member's frame, measured from the member's own joint O_i (the
//! start of its s_i): x_i along the chord to the next joint, z_i the upper normal.

use super::bounds;
use super::oil::Oil;
use crate::error::{pointer_token, Checker, Violation};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// An excavator of the paper's layout, analysed with the manipulator plane perpendicular to
/// the tracks (the critical position, docs/model.md §1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ExcavatorModel {
    /// L1 undercarriage, L2 platform, L3 boom, L4 stick, L5 bucket (eq. 1), in that order;
    /// L2 … L5 need `j_z_kg_m2` (the slew block), L3 and L4 a non-zero `s_m`.
    #[schemars(transform = members_by_position)]
    pub members: [Member; 5],
    /// The three manipulator cylinders C3, C4, C5 (eqs. 2, 10, 12, 15, 16).
    pub cylinders: Cylinders,
    /// The slew drive C2 (hydraulic motor, eq. 12 second line).
    pub slew: SlewDrive,
    /// The elastic, damped support base (eqs. 11, 14).
    pub support: SupportBase,
    /// The hydraulic oil (E_u, η).
    pub oil: Oil,
    /// Pose angles θ3o, θ4o, θ5o [deg]: each member's x-axis relative to the previous one's
    /// (paper Table 1: 35, 0, -120).
    pub pose_deg: Pose,
    /// A load in the bucket; none when omitted (the paper's unloading position).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub payload: Option<Payload>,
    /// Which kinetic-energy form to use (docs/model.md §9.5.1); default `rigid_body`.
    #[serde(default)]
    pub kinetic_energy: KineticEnergyForm,
    /// Which terms the linearization at rest keeps (docs/model.md §10); default `paper`.
    #[serde(default, skip_serializing_if = "LinearizationForm::is_paper")]
    pub linearization: LinearizationForm,
    /// Provenance of the numbers, ignored by the computation: a map from a JSON pointer
    /// relative to this model (e.g. `/members/2/mass_kg`; a pointer to an object or array
    /// covers everything below it) to a note that starts with its tag, `[PUB]` published,
    /// `[DER]` derived from published numbers, `[EST]` engineering estimate, `[CAL]`
    /// calibrated against the paper's measured behaviour. Only the tags are checked; a key
    /// naming a field the model no longer has is kept, harmless.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    #[schemars(extend("additionalProperties" = {"type": "string", "pattern": "^\\[(PUB|DER|EST|CAL)\\]"}))]
    pub provenance: BTreeMap<String, String>,
}

/// `members` item by item: L2 … L5 with a `j_z_kg_m2` (L1 with or without), the boom and
/// the stick (L3, L4) with a non-zero `s_m`.
fn members_by_position(schema: &mut schemars::Schema) {
    use serde_json::json;
    let j_z = json!({"required": ["j_z_kg_m2"], "properties": {"j_z_kg_m2": {"type": "number"}}});
    // x ≠ 0 or z ≠ 0, spelled without `not` (which generators of test data handle poorly).
    let side = |i: usize, bound: &str| {
        let mut items = vec![json!(true); i];
        items.push(serde_json::Value::Object(
            [(bound.to_string(), json!(0))].into_iter().collect(),
        ));
        json!({ "prefixItems": items })
    };
    let (above, below) = ("exclusiveMinimum", "exclusiveMaximum");
    let nonzero = [
        side(0, above),
        side(0, below),
        side(1, above),
        side(1, below),
    ];
    let long = json!({"properties": {"s_m": {"anyOf": nonzero}}});
    let both = json!({"allOf": [j_z.clone(), long]});
    let prefix = [json!(true), j_z.clone(), both.clone(), both, j_z];
    schema.insert("allOf".into(), json!([{ "prefixItems": prefix }]));
}

/// One member L_i = {s_i, t_i, m_i, J_i} (eq. 1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Member {
    /// s_i: joint O_i to the next joint O_{i+1} (for L5: to the tooth tip) [m], local (x, z).
    #[schemars(transform = bounds::finite)]
    pub s_m: [f64; 2],
    /// t_i: joint O_i to the mass centre [m], local (x, z).
    #[schemars(transform = bounds::finite)]
    pub t_m: [f64; 2],
    /// m_i [kg].
    #[schemars(transform = bounds::positive)]
    pub mass_kg: f64,
    /// Central moment of inertia about the axis parallel to Y [kg·m²].
    #[schemars(transform = bounds::positive)]
    pub j_y_kg_m2: f64,
    /// Central moment of inertia about the vertical axis [kg·m²] (slew block; not used for L1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(transform = bounds::positive)]
    pub j_z_kg_m2: Option<f64>,
}

/// The manipulator cylinders.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Cylinders {
    /// C3, drives θ3 (between L2 and L3).
    pub boom: Cylinder,
    /// C4, drives θ4 (between L3 and L4).
    pub stick: Cylinder,
    /// C5, drives θ5 (between L4 and L5, usually through a four-bar linkage).
    pub bucket: Cylinder,
}

impl Cylinders {
    /// (JSON key, cylinder) in joint order θ3, θ4, θ5.
    pub fn iter(&self) -> [(&'static str, &Cylinder); 3] {
        [
            ("boom", &self.boom),
            ("stick", &self.stick),
            ("bucket", &self.bucket),
        ]
    }
}

/// A hydraulic cylinder C_i = {D, d_rod, c_p, c_k, m_c, n_c} (eq. 2) with what eqs. 12 and
/// 16 need.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Cylinder {
    /// Bore D [m] (piston diameter; A1 = πD²/4).
    #[schemars(transform = bounds::positive)]
    pub bore_m: f64,
    /// Rod diameter [m] (A2 = π(D² − rod²)/4).
    #[schemars(transform = bounds::positive)]
    pub rod_m: f64,
    /// c_p: pin-to-pin length fully retracted [m].
    #[schemars(transform = bounds::positive)]
    pub c_min_m: f64,
    /// c_k: pin-to-pin length fully extended [m].
    #[schemars(transform = bounds::positive)]
    pub c_max_m: f64,
    /// n_c: cylinders acting in parallel (default 1).
    #[serde(default = "one", deserialize_with = "bounds::whole")]
    #[schemars(range(min = 1, max = u32::MAX))]
    pub count: u32,
    /// Mass of one cylinder [kg], lumped half at each attachment point (docs/model.md §2).
    /// Default 0: the member masses already contain the cylinders.
    #[serde(default)]
    #[schemars(transform = bounds::non_negative)]
    pub mass_kg: f64,
    /// V1: dead volume of the head (piston-side) chamber and its hoses [m³].
    #[schemars(transform = bounds::non_negative)]
    pub dead_volume_head_m3: f64,
    /// V2: dead volume of the rod-side chamber and its hoses [m³].
    #[schemars(transform = bounds::non_negative)]
    pub dead_volume_rod_m3: f64,
    /// l: piston (guide) length in eq. 16 [m].
    #[schemars(transform = bounds::positive)]
    pub piston_length_m: f64,
    /// Diametral clearance D − d between piston and bore [m] (eq. 16).
    #[schemars(transform = bounds::positive)]
    pub clearance_m: f64,
    /// How eq. 16's gap term (D − d) is read (docs/model.md §9.5.3); default diametral.
    #[serde(default)]
    pub clearance_reading: ClearanceReading,
    /// Where the cylinder acts: pins, a four-bar linkage, or a given moment arm.
    pub attachment: Attachment,
    /// Setting of the port relief valves of both chambers [Pa] (default
    /// [`DEFAULT_CYLINDER_RELIEF_PA`]). Used by the nonlinear model (docs/model.md §10) and by
    /// the linear model's range check (`linear_valid_until_s`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(transform = bounds::positive)]
    pub relief_pa: Option<f64>,
}

/// Port relief setting of the manipulator cylinders when a model gives none [Pa]: the 16 t
/// class's main relief (34.3 MPa, the pressure its digging forces are rated at).
pub const DEFAULT_CYLINDER_RELIEF_PA: f64 = 34.3e6;

/// Swing (slew motor) relief setting when a model gives none [Pa] (16 t class: 22.55 MPa).
pub const DEFAULT_SWING_RELIEF_PA: f64 = 22.55e6;

impl Cylinder {
    /// The relief setting in force [Pa].
    pub fn relief_setting_pa(&self) -> f64 {
        self.relief_pa.unwrap_or(DEFAULT_CYLINDER_RELIEF_PA)
    }
}

fn one() -> u32 {
    1
}

/// Eq. 16's (D − d): the paper does not say whether it is diametral or radial.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ClearanceReading {
    /// The gap term is the diametral clearance `clearance_m` itself (default).
    #[default]
    Diametral,
    /// The gap term is the radial gap `clearance_m / 2` (8× the damping, about).
    Radial,
}

/// How a cylinder is attached; its transmission function i_c = ∂c/∂θ follows from it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Attachment {
    /// Pinned between the two members of its joint.
    Pins {
        /// Barrel (base) pin.
        base: Pin,
        /// Rod-eye pin.
        rod: Pin,
    },
    /// Bucket cylinder through a four-bar linkage: base on the stick, rod eye at the joint J
    /// of the guide link G-J (pivot G on the stick) and the connecting link J-K (K on the
    /// bucket).
    FourBar(FourBar),
    /// The transmission given directly: i_c = ∂c/∂θ [m/rad] (signed: positive when the
    /// cylinder extends as θ grows) and the cylinder length at the pose.
    MomentArm {
        /// i_c [m/rad], not zero.
        #[schemars(transform = bounds::finite, extend("not" = {"const": 0}))]
        moment_arm_m: f64,
        /// c at the pose [m].
        #[schemars(transform = bounds::positive)]
        length_m: f64,
    },
}

/// A pin on a member, (x, z) in its frame from its joint O_i.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Pin {
    pub member: MemberId,
    /// (x, z) [m].
    #[schemars(transform = bounds::finite)]
    pub at_m: [f64; 2],
}

/// Member names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub enum MemberId {
    L1,
    L2,
    L3,
    L4,
    L5,
}

impl MemberId {
    /// 0-based index into `members`.
    pub fn index(self) -> usize {
        self as usize
    }
}

/// The bucket linkage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FourBar {
    /// Cylinder base pin (on L4).
    pub base: Pin,
    /// Guide-link pivot G (on L4).
    pub guide_pivot: Pin,
    /// Guide link length |GJ| [m].
    #[schemars(transform = bounds::positive)]
    pub guide_link_m: f64,
    /// Connecting link length |JK| [m].
    #[schemars(transform = bounds::positive)]
    pub connecting_link_m: f64,
    /// Bucket pin K of the connecting link (on L5).
    pub bucket_pin: Pin,
    /// Side of the directed line G→K on which J lies (default `left`: for the usual layout,
    /// K ahead of G, this is the outer, +z side).
    #[serde(default)]
    pub j_side: LinkSide,
}

/// Left or right of a directed line in the X-Z plane (X right, Z up).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum LinkSide {
    #[default]
    Left,
    Right,
}

/// The slew drive: hydraulic motor(s) through a gear to the platform.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SlewDrive {
    /// d21 referred to the platform [m³/rad] (or give the motor's with `gear_ratio`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(transform = bounds::positive)]
    pub displacement_m3_per_rad: Option<f64>,
    /// Motor displacement per radian of the motor shaft [m³/rad].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(transform = bounds::positive)]
    pub motor_displacement_m3_per_rad: Option<f64>,
    /// Motor turns per platform turn.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(transform = bounds::positive)]
    pub gear_ratio: Option<f64>,
    /// V21 = V22: oil volume of each motor duct [m³].
    #[schemars(transform = bounds::positive)]
    pub duct_volume_m3: f64,
    /// b2 at the platform [N·m·s/rad] (or give `damping_ratio`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(transform = bounds::non_negative)]
    pub damping_nms_per_rad: Option<f64>,
    /// ζ of the slew mode: b2 = 2ζ√(k2·M22).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(transform = bounds::non_negative)]
    pub damping_ratio: Option<f64>,
    /// Swing relief setting [Pa] (default [`DEFAULT_SWING_RELIEF_PA`]). The slew stays a
    /// linear block in every model; the setting is reported beside its pressures.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(transform = bounds::positive)]
    pub relief_pa: Option<f64>,
}

/// The tracked support base: two vertical spring-dampers, one under each track, at X = ±a.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SupportBase {
    /// Track gauge (centre to centre) [m]; a = gauge/2.
    #[schemars(transform = bounds::positive)]
    pub gauge_m: f64,
    /// Shoe width [m].
    #[schemars(transform = bounds::positive)]
    pub shoe_width_m: f64,
    /// Track length bearing on the ground [m] (A1 = length × shoe width).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(transform = bounds::positive)]
    pub bearing_length_m: Option<f64>,
    /// Height of the L1 mass centre O above the ground [m] (working range, lift chart).
    #[schemars(transform = bounds::non_negative)]
    pub centre_height_m: f64,
    /// E_ro: modulus of subgrade reaction [N/m³] (eq. 11), or give `soil` or `k_o_n_per_m`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(transform = bounds::positive)]
    pub reaction_modulus_n_per_m3: Option<f64>,
    /// A soil preset instead of E_ro (mid-range of Bowles, Table 9-1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub soil: Option<Soil>,
    /// E_po: damping modulus [s] (eq. 14), or give `b_o_ns_per_m`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(transform = bounds::non_negative)]
    pub damping_modulus_s: Option<f64>,
    /// k_o under one track [N/m], given directly.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(transform = bounds::positive)]
    pub k_o_n_per_m: Option<f64>,
    /// b_o under one track [N·s/m], given directly.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(transform = bounds::non_negative)]
    pub b_o_ns_per_m: Option<f64>,
    /// What eq. 11's A1 is (docs/model.md §9.5.2); default `per_track`.
    #[serde(default)]
    pub footprint: Footprint,
    /// X of the tipping line [m]; default the near track's outer edge, a + shoe/2.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(transform = bounds::finite)]
    pub tipping_line_x_m: Option<f64>,
    /// The ground under the tracks (docs/model.md §3, §10); default `two_springs`.
    #[serde(default, skip_serializing_if = "GroundLaw::is_two_springs")]
    pub ground_law: GroundLaw,
    /// k_t: tangential (horizontal) stiffness of the ground under one track [N/m], the
    /// spring that ties each shoe's centre-bottom point in place; used by the `winkler`
    /// ground law (default k_o).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(transform = bounds::positive)]
    pub tangential_stiffness_n_per_m: Option<f64>,
}

/// What the tracks stand on in the linear model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum GroundLaw {
    /// The paper's eq. 11: one vertical spring-damper under each track at X = ±a, attached at
    /// the L1 mass centre's height (six coordinates, default).
    #[default]
    TwoSprings,
    /// Each track a rigid shoe of width w on a Winkler foundation, its bottom h below the L1
    /// mass centre, tied horizontally by a tangential spring k_t: the nonlinear model's
    /// ground linearized at rest (docs/model.md §10). Adds the coordinate `x1` [m], the
    /// horizontal displacement of the L1 mass centre, after `theta5`; K on (θ0, θ1, x1):
    /// 2k_o, 2k_o(a² + w²/12) + 2k_t h², 2k_t h (θ1-x1), 2k_t.
    Winkler,
}

impl GroundLaw {
    fn is_two_springs(&self) -> bool {
        *self == GroundLaw::TwoSprings
    }
}

/// Which second-order terms the linear model keeps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum LinearizationForm {
    /// The paper's K = K_base + K_act + K_grav (default).
    #[default]
    Paper,
    /// The paper's K plus the two terms it omits: the geometric stiffness of the preloaded
    /// cylinders, −Σ n_i F_i ∂²c_i/∂q², and −W h in K11 (the ground reactions act h below
    /// the L1 mass centre). This is the nonlinear model's exact linearization at rest.
    Complete,
}

impl LinearizationForm {
    fn is_paper(&self) -> bool {
        *self == LinearizationForm::Paper
    }
}

impl SupportBase {
    /// a = gauge/2 [m].
    pub fn half_gauge_m(&self) -> f64 {
        self.gauge_m / 2.0
    }

    /// The tipping line used: given, or a + shoe/2.
    pub fn tipping_line_m(&self) -> f64 {
        self.tipping_line_x_m
            .unwrap_or(self.gauge_m / 2.0 + self.shoe_width_m / 2.0)
    }
}

/// Eq. 11's A1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Footprint {
    /// A1 = one track's footprint; each of the two springs gets k_o = E_ro·A1 (default).
    #[default]
    PerTrack,
    /// A1 = both tracks' footprint, given to each spring (doubles the ground stiffness).
    BothTracks,
}

/// Soil presets: subgrade moduli from Bowles, Foundation Analysis and Design, Table 9-1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Soil {
    /// 4.8 - 16 MN/m³.
    LooseSand,
    /// 9.6 - 80 MN/m³.
    MediumDenseSand,
    /// 64 - 128 MN/m³.
    DenseSand,
    /// 12 - 48 MN/m³.
    Clay,
    /// The paper's 550 MN/m³: compacted gravel, rock or concrete.
    CompactedGravel,
}

impl Soil {
    /// (low, high) E_ro [N/m³] of the preset's range.
    pub fn range_n_per_m3(self) -> (f64, f64) {
        match self {
            Soil::LooseSand => (4.8e6, 16e6),
            Soil::MediumDenseSand => (9.6e6, 80e6),
            Soil::DenseSand => (64e6, 128e6),
            Soil::Clay => (12e6, 48e6),
            Soil::CompactedGravel => (550e6, 550e6),
        }
    }

    /// The value used: the middle of the range.
    pub fn reaction_modulus_n_per_m3(self) -> f64 {
        let (lo, hi) = self.range_n_per_m3();
        0.5 * (lo + hi)
    }
}

/// Pose angles [deg].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(transform = bounds::finite)]
pub struct Pose {
    /// θ3o: boom relative to the platform.
    pub theta3: f64,
    /// θ4o: stick relative to the boom.
    pub theta4: f64,
    /// θ5o: bucket relative to the stick.
    pub theta5: f64,
}

impl Pose {
    /// [θ3o, θ4o, θ5o] in radians.
    pub fn radians(&self) -> [f64; 3] {
        [self.theta3, self.theta4, self.theta5].map(f64::to_radians)
    }
}

/// A load carried by the bucket (docs/model.md §2: the model states which form it uses).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Payload {
    /// A point mass added at a point of the bucket (L5 frame from O5); no own inertia.
    PointMass {
        /// [kg].
        #[schemars(transform = bounds::positive)]
        mass_kg: f64,
        /// Where, (x, z) in the bucket's frame from O5 [m].
        #[schemars(transform = bounds::finite)]
        at_m: [f64; 2],
    },
    /// The loaded bucket replaces L5's m5, t5 and J5 (e.g. 1 540 kg, (0.62, 0.12), 450 kg m²
    /// for 0.6 m³ at 1.7 t/m³).
    LoadedBucket {
        /// [kg], at least the empty bucket's.
        #[schemars(transform = bounds::positive)]
        mass_kg: f64,
        /// Mass centre, (x, z) in the bucket's frame from O5 [m].
        #[schemars(transform = bounds::finite)]
        t_m: [f64; 2],
        /// [kg·m²].
        #[schemars(transform = bounds::positive)]
        j_y_kg_m2: f64,
        /// [kg·m²].
        #[schemars(transform = bounds::positive)]
        j_z_kg_m2: f64,
    },
}

/// Eq. 6 writes rotational kinetic energy with joint rates; docs/model.md §2 uses absolute rates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum KineticEnergyForm {
    /// J_iy ω_iᵀω_i with ω_i = ∂φ_i/∂q, φ_i the absolute angle (eq. 7's implication; default).
    #[default]
    RigidBody,
    /// Eq. 6 literally: J_1y θ̇1² + J_2y θ̇1² + J_3y θ̇3² + J_4y θ̇4² + J_5y θ̇5².
    JointRate,
}

/// The provenance tags a note must start with.
pub const PROVENANCE_TAGS: [&str; 4] = ["[PUB]", "[DER]", "[EST]", "[CAL]"];

impl ExcavatorModel {
    /// Every rule, every violation with its pointer (`at` is the model's, e.g. `/model`).
    pub fn validate(&self, at: &str) -> Result<(), Vec<Violation>> {
        let mut c = Checker::default();
        let names = ["L1", "L2", "L3", "L4", "L5"];
        for (i, m) in self.members.iter().enumerate() {
            let p = format!("{at}/members/{i}");
            for (k, v) in [("s_m", m.s_m), ("t_m", m.t_m)] {
                for (j, x) in v.iter().enumerate() {
                    c.finite(&format!("{p}/{k}/{j}"), *x);
                }
            }
            c.positive(&format!("{p}/mass_kg"), m.mass_kg);
            c.positive(&format!("{p}/j_y_kg_m2"), m.j_y_kg_m2);
            match m.j_z_kg_m2 {
                Some(j) => {
                    c.positive(&format!("{p}/j_z_kg_m2"), j);
                }
                None if i >= 1 => c.push(
                    format!("{p}/j_z_kg_m2"),
                    format!(
                        "is required for {} (it enters the slew block M22)",
                        names[i]
                    ),
                ),
                None => {}
            }
        }
        for (i, s) in self.members.iter().take(4).map(|m| m.s_m).enumerate() {
            if s[0].hypot(s[1]) == 0.0 && i >= 2 {
                c.push(
                    format!("{at}/members/{i}/s_m"),
                    "a manipulator member must have a non-zero length",
                );
            }
        }
        let pose = &self.pose_deg;
        for (k, v) in [
            ("theta3", pose.theta3),
            ("theta4", pose.theta4),
            ("theta5", pose.theta5),
        ] {
            c.finite(&format!("{at}/pose_deg/{k}"), v);
        }
        for (i, (key, cyl)) in self.cylinders.iter().into_iter().enumerate() {
            validate_cylinder(&mut c, &format!("{at}/cylinders/{key}"), cyl, i + 3);
        }
        self.validate_slew(&mut c, &format!("{at}/slew"));
        self.validate_support(&mut c, &format!("{at}/support"));
        if let Err(v) = self.oil.resolve(&format!("{at}/oil")) {
            c.violations.extend(v);
        }
        self.validate_payload(&mut c, at);
        self.validate_provenance(&mut c, at);
        // The geometry at the pose (cylinder lengths within their strokes, the linkage
        // closed) needs the kinematics: `assembly::kinematics::check_pose` checks it, after
        // this, so that the model does not depend on the stage that consumes it.
        c.into_result()
    }

    fn validate_slew(&self, c: &mut Checker, p: &str) {
        let s = &self.slew;
        match (
            s.displacement_m3_per_rad,
            s.motor_displacement_m3_per_rad,
            s.gear_ratio,
        ) {
            (Some(d), None, None) => {
                c.positive(&format!("{p}/displacement_m3_per_rad"), d);
            }
            (None, Some(d), Some(g)) => {
                c.positive(&format!("{p}/motor_displacement_m3_per_rad"), d);
                c.positive(&format!("{p}/gear_ratio"), g);
            }
            _ => c.push(
                p,
                "give either displacement_m3_per_rad (at the platform) or motor_displacement_m3_per_rad with gear_ratio",
            ),
        }
        c.positive(&format!("{p}/duct_volume_m3"), s.duct_volume_m3);
        if let Some(r) = s.relief_pa {
            c.positive(&format!("{p}/relief_pa"), r);
        }
        match (s.damping_nms_per_rad, s.damping_ratio) {
            (Some(b), None) => {
                c.non_negative(&format!("{p}/damping_nms_per_rad"), b);
            }
            (None, Some(z)) => {
                c.non_negative(&format!("{p}/damping_ratio"), z);
            }
            _ => c.push(
                p,
                "give exactly one of damping_nms_per_rad and damping_ratio",
            ),
        }
    }

    fn validate_support(&self, c: &mut Checker, p: &str) {
        let s = &self.support;
        let gauge_ok = c.positive(&format!("{p}/gauge_m"), s.gauge_m);
        let shoe_ok = c.positive(&format!("{p}/shoe_width_m"), s.shoe_width_m);
        c.non_negative(&format!("{p}/centre_height_m"), s.centre_height_m);
        if let Some(l) = s.bearing_length_m {
            c.positive(&format!("{p}/bearing_length_m"), l);
        }
        match (s.k_o_n_per_m, s.reaction_modulus_n_per_m3, s.soil) {
            (Some(k), None, None) => {
                c.positive(&format!("{p}/k_o_n_per_m"), k);
            }
            (None, e, soil) if e.is_some() != soil.is_some() => {
                if let Some(e) = e {
                    c.positive(&format!("{p}/reaction_modulus_n_per_m3"), e);
                }
                if s.bearing_length_m.is_none() {
                    c.push(
                        format!("{p}/bearing_length_m"),
                        "is required to compute k_o = E_ro·A1 (eq. 11)",
                    );
                }
            }
            _ => c.push(
                p,
                "give exactly one of k_o_n_per_m, reaction_modulus_n_per_m3 and soil",
            ),
        }
        match (s.b_o_ns_per_m, s.damping_modulus_s) {
            (Some(b), None) => {
                c.non_negative(&format!("{p}/b_o_ns_per_m"), b);
            }
            (None, Some(e)) => {
                c.non_negative(&format!("{p}/damping_modulus_s"), e);
            }
            _ => c.push(
                p,
                "give exactly one of b_o_ns_per_m and damping_modulus_s (b_o = 2·k_o·E_po, eq. 14)",
            ),
        }
        if let Some(k) = s.tangential_stiffness_n_per_m {
            c.positive(&format!("{p}/tangential_stiffness_n_per_m"), k);
        }
        if let Some(x) = s.tipping_line_x_m {
            if c.finite(&format!("{p}/tipping_line_x_m"), x) && gauge_ok && shoe_ok {
                let a = s.half_gauge_m();
                if x < a {
                    c.push(
                        format!("{p}/tipping_line_x_m"),
                        format!(
                            "must not lie inside the gauge: {x} m is less than half the gauge a = {a} m (the near track's centreline)"
                        ),
                    );
                }
            }
        }
    }

    fn validate_payload(&self, c: &mut Checker, at: &str) {
        let Some(payload) = &self.payload else { return };
        let p = format!("{at}/payload");
        let bucket = &self.members[4];
        match payload {
            Payload::PointMass { mass_kg, at_m } => {
                let p = format!("{p}/point_mass");
                c.positive(&format!("{p}/mass_kg"), *mass_kg);
                for (j, x) in at_m.iter().enumerate() {
                    c.finite(&format!("{p}/at_m/{j}"), *x);
                }
            }
            Payload::LoadedBucket {
                mass_kg,
                t_m,
                j_y_kg_m2,
                j_z_kg_m2,
            } => {
                let p = format!("{p}/loaded_bucket");
                if c.positive(&format!("{p}/mass_kg"), *mass_kg)
                    && bucket.mass_kg.is_finite()
                    && *mass_kg < bucket.mass_kg
                {
                    c.push(
                        format!("{p}/mass_kg"),
                        format!(
                            "a loaded bucket must weigh at least the empty bucket ({} kg), got {mass_kg}",
                            bucket.mass_kg
                        ),
                    );
                }
                for (j, x) in t_m.iter().enumerate() {
                    c.finite(&format!("{p}/t_m/{j}"), *x);
                }
                c.positive(&format!("{p}/j_y_kg_m2"), *j_y_kg_m2);
                c.positive(&format!("{p}/j_z_kg_m2"), *j_z_kg_m2);
            }
        }
        // A bucket of mass 0 means none is fitted: nothing could hold the load.
        if bucket.mass_kg == 0.0 {
            c.push(
                p,
                format!("a payload needs a bucket to carry it, but the bucket ({at}/members/4) has mass 0"),
            );
        }
    }

    fn validate_provenance(&self, c: &mut Checker, at: &str) {
        if self.provenance.is_empty() {
            return;
        }
        for (key, note) in &self.provenance {
            let p = format!("{at}/provenance/{}", pointer_token(key));
            if !PROVENANCE_TAGS.iter().any(|t| note.starts_with(t)) {
                c.push(
                    &p,
                    format!("must start with one of {}", PROVENANCE_TAGS.join(", ")),
                );
            }
        }
    }
}

impl Cylinder {
    /// A1 = πD²/4 [m²].
    pub fn head_area_m2(&self) -> f64 {
        std::f64::consts::FRAC_PI_4 * self.bore_m * self.bore_m
    }

    /// A2 = π(D² − d_rod²)/4 [m²].
    pub fn rod_area_m2(&self) -> f64 {
        std::f64::consts::FRAC_PI_4 * (self.bore_m * self.bore_m - self.rod_m * self.rod_m)
    }
}

fn validate_cylinder(c: &mut Checker, p: &str, cyl: &Cylinder, joint: usize) {
    let bore_ok = c.positive(&format!("{p}/bore_m"), cyl.bore_m);
    if c.positive(&format!("{p}/rod_m"), cyl.rod_m) && bore_ok && cyl.rod_m >= cyl.bore_m {
        c.push(
            format!("{p}/rod_m"),
            format!(
                "the rod ({} m) must be thinner than the bore ({} m)",
                cyl.rod_m, cyl.bore_m
            ),
        );
    }
    let lo = c.positive(&format!("{p}/c_min_m"), cyl.c_min_m);
    if c.positive(&format!("{p}/c_max_m"), cyl.c_max_m) && lo && cyl.c_max_m <= cyl.c_min_m {
        c.push(
            format!("{p}/c_max_m"),
            format!(
                "must exceed c_min_m = {} m, got {}",
                cyl.c_min_m, cyl.c_max_m
            ),
        );
    }
    if cyl.count == 0 {
        c.push(
            format!("{p}/count"),
            "at least one cylinder is needed, got 0",
        );
    }
    c.non_negative(&format!("{p}/mass_kg"), cyl.mass_kg);
    c.non_negative(&format!("{p}/dead_volume_head_m3"), cyl.dead_volume_head_m3);
    c.non_negative(&format!("{p}/dead_volume_rod_m3"), cyl.dead_volume_rod_m3);
    c.positive(&format!("{p}/piston_length_m"), cyl.piston_length_m);
    if let Some(r) = cyl.relief_pa {
        c.positive(&format!("{p}/relief_pa"), r);
    }
    if c.positive(&format!("{p}/clearance_m"), cyl.clearance_m)
        && bore_ok
        && cyl.clearance_m >= cyl.bore_m
    {
        c.push(
            format!("{p}/clearance_m"),
            format!(
                "must be smaller than the bore ({} m), got {}",
                cyl.bore_m, cyl.clearance_m
            ),
        );
    }
    let prev = ["L2", "L3", "L4"][joint - 3];
    let next = ["L3", "L4", "L5"][joint - 3];
    let pa = format!("{p}/attachment");
    let pin = |c: &mut Checker, at: &str, pin: &Pin, allowed: &[MemberId]| {
        for (j, x) in pin.at_m.iter().enumerate() {
            c.finite(&format!("{at}/at_m/{j}"), *x);
        }
        if !allowed.contains(&pin.member) {
            let names: Vec<String> = allowed.iter().map(|m| format!("{m:?}")).collect();
            c.push(
                format!("{at}/member"),
                format!(
                    "must be one of {} for this cylinder, got {:?}",
                    names.join(", "),
                    pin.member
                ),
            );
        }
    };
    let joint_members = [MemberId::L2, MemberId::L3, MemberId::L4, MemberId::L5];
    let (mp, mn) = (joint_members[joint - 3], joint_members[joint - 2]);
    match &cyl.attachment {
        Attachment::Pins { base, rod } => {
            pin(c, &format!("{pa}/pins/base"), base, &[mp, mn]);
            pin(c, &format!("{pa}/pins/rod"), rod, &[mp, mn]);
            if base.member == rod.member {
                c.push(
                    format!("{pa}/pins/rod/member"),
                    format!("the pins must be on the two members of the joint ({prev} and {next}), both are on {:?}", rod.member),
                );
            }
        }
        Attachment::FourBar(fb) => {
            let q = format!("{pa}/four_bar");
            if joint != 5 {
                c.push(&q, "a four-bar linkage drives the bucket only");
            }
            pin(c, &format!("{q}/base"), &fb.base, &[mp]);
            pin(c, &format!("{q}/guide_pivot"), &fb.guide_pivot, &[mp]);
            pin(c, &format!("{q}/bucket_pin"), &fb.bucket_pin, &[mn]);
            c.positive(&format!("{q}/guide_link_m"), fb.guide_link_m);
            c.positive(&format!("{q}/connecting_link_m"), fb.connecting_link_m);
        }
        Attachment::MomentArm {
            moment_arm_m,
            length_m,
        } => {
            let q = format!("{pa}/moment_arm");
            if c.finite(&format!("{q}/moment_arm_m"), *moment_arm_m) && *moment_arm_m == 0.0 {
                c.push(
                    format!("{q}/moment_arm_m"),
                    "must not be zero: the cylinder would not drive its joint",
                );
            }
            c.positive(&format!("{q}/length_m"), *length_m);
        }
    }
}
