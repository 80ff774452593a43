//! Stage 2: from a validated model to the linear system M, F, K (docs/model.md §2-6), plus what
//! the indicators need later (static reactions, ground springs, chamber pressure gains).

pub mod excavator;
pub mod kinematics;
pub mod nonlinear;

use crate::error::Violation;
use crate::model::{Limits, Model};
use crate::system::LinearSystem;
use schemars::JsonSchema;
use serde::Serialize;

/// The assembled system and, for an excavator, its machine-specific quantities.
#[derive(Debug, Clone)]
pub struct Assembled {
    pub system: LinearSystem,
    pub excavator: Option<ExcavatorAssembly>,
}

/// Assemble any model. Violations carry pointers relative to the request (`/model/…`).
pub fn assemble(model: &Model, limits: &Limits) -> Result<Assembled, Vec<Violation>> {
    assemble_dense_up_to(model, limits, crate::system::DENSE_COPY_MAX_DOFS)
}

/// As [`assemble`], a matrices model keeping dense copies only up to `dense_max` DOFs (see
/// [`crate::analysis::dense_copy_max_dofs`]).
pub fn assemble_dense_up_to(
    model: &Model,
    limits: &Limits,
    dense_max: usize,
) -> Result<Assembled, Vec<Violation>> {
    match model {
        Model::Matrices(m) => Ok(Assembled {
            system: m.to_system_dense_up_to("/model", limits.max_dofs, dense_max)?,
            excavator: None,
        }),
        Model::Excavator(x) => {
            let (system, excavator) = excavator::assemble(x, "/model")?;
            Ok(Assembled {
                system,
                excavator: Some(excavator),
            })
        }
    }
}

/// Machine quantities beside M, F, K.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct ExcavatorAssembly {
    /// Sum of every mass in the model [kg] (must equal the machine's).
    pub total_mass_kg: f64,
    /// The derived table: every intermediate quantity with unit and source.
    pub derived: Vec<Derived>,
    /// Static track reactions and the static stability ratio (docs/model.md §6).
    pub statics: StaticReactions,
    /// The ground springs and dampers under the tracks.
    pub ground: GroundSprings,
    /// Cylinder chambers: static pressure and the pressure change per radian of the joint.
    pub chambers: Vec<Chamber>,
    /// The oil properties used and where they came from.
    pub oil: OilProperties,
    /// Remarks a user should read (e.g. K indefinite: statically unstable pose).
    pub notes: Vec<String>,
    /// The machine at rest in the X-Z plane, for drawing it.
    pub geometry: PoseGeometry,
}

/// The machine at rest in the X-Z plane (docs/model.md §1-§2), every point from the same
/// chain the model is assembled from (`src/assembly/kinematics.rs`): what a client needs to
/// draw it, and to check its own kinematics against.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct PoseGeometry {
    /// The joints O1 … O5 (O1 the L1 mass centre, the origin) and then the bucket's tooth
    /// tip, (X, Z) [m].
    pub joints_m: Vec<[f64; 2]>,
    /// The members' absolute in-plane angles φ1 … φ5 [rad].
    pub angles_rad: Vec<f64>,
    /// The cylinders drawn pin to pin (one entry per group; none for a cylinder given by
    /// its moment arm).
    pub cylinders: Vec<CylinderGeometry>,
    /// The whole machine's mass centre (X, Z) [m].
    pub mass_centre_m: [f64; 2],
    /// Half the track gauge a [m]: the near track at X = +a, the far one at −a.
    pub half_gauge_m: f64,
    /// Width of a track shoe [m].
    pub shoe_width_m: f64,
    /// Z of the shoes' bottom, the ground at rest [m] (−`support.centre_height_m`).
    pub ground_z_m: f64,
}

/// One cylinder at rest: its pins and, for a four-bar linkage, G, J and K.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct CylinderGeometry {
    /// `boom`, `stick` or `bucket`.
    pub name: String,
    /// Base pin (X, Z) [m].
    pub base_m: [f64; 2],
    /// Rod pin (X, Z) [m]; for a four-bar linkage the joint J.
    pub rod_m: [f64; 2],
    /// Four-bar linkage: guide pivot G, joint J, bucket pin K (X, Z) [m].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub linkage_m: Option<[[f64; 2]; 3]>,
}

/// One derived quantity.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct Derived {
    /// Symbol or name, e.g. `k_o`, `c3`, `i_c3`, `k_3`.
    pub name: String,
    pub value: f64,
    /// SI unit, e.g. `N/m`.
    pub unit: String,
    /// Equation or input it came from, e.g. `eq. 11: E_ro · A_1`.
    pub source: String,
}

/// Static equilibrium (docs/model.md §6).
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct StaticReactions {
    /// Total weight W [N].
    pub weight_n: f64,
    /// Reaction of the near track (X = +a, manipulator side) [N].
    pub near_track_n: f64,
    /// Reaction of the far track (X = -a), the one that unloads [N].
    pub far_track_n: f64,
    /// X of the tipping line [m] (default: near track's outer edge).
    pub tipping_line_x_m: f64,
    /// Stabilizing moment about the tipping line [N·m].
    pub stabilizing_moment_nm: f64,
    /// Overturning moment about the tipping line [N·m].
    pub overturning_moment_nm: f64,
    /// Stabilizing over overturning moment (∞ is reported as null by JSON: no overturning).
    pub stability_ratio: f64,
}

impl StaticReactions {
    /// The machine cannot stand at rest on unilateral ground: the static stability ratio is
    /// below 1 (the mass centre beyond the tipping line) or the far track would have to pull.
    pub fn statically_unstable(&self) -> bool {
        self.stability_ratio < 1.0 || self.far_track_n < 0.0
    }
}

/// Two vertical ground springs at X = ±a (eq. 11, 14).
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct GroundSprings {
    /// Stiffness under one track [N/m].
    pub k_o_n_per_m: f64,
    /// Damping under one track [N·s/m].
    pub b_o_ns_per_m: f64,
    /// Half the track gauge a [m].
    pub half_gauge_m: f64,
}

/// One cylinder chamber, for the dynamic pressure change Δp = E·A·Δc / V.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct Chamber {
    /// e.g. `boom head`, `stick rod`.
    pub name: String,
    /// Index of the joint coordinate the cylinder drives.
    pub coordinate: usize,
    /// Static holding pressure [Pa] (gauge).
    pub static_pressure_pa: f64,
    /// Pressure change per radian of the joint coordinate [Pa/rad] (sign included).
    pub dp_per_rad: f64,
    /// Area the chamber's pressure acts on, one cylinder [m²] (A1 head, A2 rod).
    pub area_m2: f64,
    /// Setting of the chamber's port relief valve [Pa] (the cylinder's `relief_pa`).
    pub relief_pa: f64,
}

/// Oil properties of the run (docs/model.md §5).
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct OilProperties {
    /// Effective bulk modulus E_u [Pa].
    pub bulk_modulus_pa: f64,
    /// Dynamic viscosity η [Pa·s].
    pub viscosity_pa_s: f64,
    /// Temperature [°C], when the properties were derived from one.
    pub temperature_c: Option<f64>,
    /// Where E_u and η came from, e.g. `given` or `ISO VG 46 at 80 °C: Walther …`.
    pub source: String,
}
