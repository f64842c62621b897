//! A simulated module's settings: the sim plugin's own config table
//! (`driver = { plugin = "sim", config = { … } }`), read by the plugin and by the world process.

use serde::Deserialize;

/// Sensor noise (standard deviations); all zero by default.
#[derive(Debug, Clone, Copy, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Noise {
    /// Position noise `[rad]`.
    pub position_rad: f64,
    /// Velocity noise `[rad/s]`.
    pub velocity_rad_s: f64,
    /// Current noise `[A]`.
    pub current_a: f64,
}

/// Settings shared by the motors.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MotorSettings {
    /// Position gain `[N·m/rad]`. By default, peak torque / 0.05 rad.
    pub kp_nm_per_rad: Option<f64>,
    /// Damping gain `[N·m·s/rad]`. By default, critical damping of the rotor.
    pub kd_nm_s_per_rad: Option<f64>,
    /// Rotor inertia at the output `[kg·m²]`. By default, 0.03.
    pub rotor_inertia_kgm2: f64,
    /// Viscous friction at the output `[N·m·s/rad]`. By default, 0.2.
    pub friction_nm_s_per_rad: f64,
    /// Motor-side encoder resolution `[bits per motor turn]`. By default, 14 (the output
    /// resolution is this times the gear ratio).
    pub encoder_bits: u32,
    /// Thermal time constant `[s]`. By default, 600.
    pub thermal_time_constant_s: f64,
}

impl Default for MotorSettings {
    fn default() -> Self {
        Self {
            kp_nm_per_rad: None,
            kd_nm_s_per_rad: None,
            rotor_inertia_kgm2: 0.03,
            friction_nm_s_per_rad: 0.2,
            encoder_bits: 14,
            thermal_time_constant_s: 600.0,
        }
    }
}

/// Where a sim module's physics runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WorldLink {
    /// In the arm's world process when one runs in the namespace, else alone.
    #[default]
    Auto,
    /// Alone: the module on a fixed base with its load as a point mass.
    Off,
    /// In the world process; configure fails without one.
    Required,
}

/// What a contact does, by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ContactKind {
    /// Stop the arm where it touched.
    #[default]
    Stop,
    /// Report only.
    Report,
    /// A spring-damper push out of the obstacle.
    Penalty,
}

/// What the world does at a contact (`contact = { response = "penalty" }`; the world is one,
/// so the first module's table decides).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ContactSettings {
    /// `stop` (default), `report` or `penalty`.
    pub response: ContactKind,
    /// The penalty's spring `[N/m]`. By default, 50 000.
    pub stiffness_n_per_m: f64,
    /// The penalty's damper `[N·s/m]`. By default, 500.
    pub damping_n_s_per_m: f64,
}

impl Default for ContactSettings {
    fn default() -> Self {
        Self {
            response: ContactKind::Stop,
            stiffness_n_per_m: 50_000.0,
            damping_n_s_per_m: 500.0,
        }
    }
}

impl ContactSettings {
    /// The response these settings ask for; refuses a negative or non-finite gain.
    pub fn response(&self) -> Result<crate::ContactResponse, crate::WorldError> {
        let (k, c) = (self.stiffness_n_per_m, self.damping_n_s_per_m);
        if !(k.is_finite() && k >= 0.0 && c.is_finite() && c >= 0.0) {
            return Err(crate::WorldError::Config(format!(
                "contact: stiffness {k} N/m and damping {c} N·s/m must be finite and ≥ 0"
            )));
        }
        Ok(match self.response {
            ContactKind::Stop => crate::ContactResponse::Stop,
            ContactKind::Report => crate::ContactResponse::Report,
            ContactKind::Penalty => crate::ContactResponse::Penalty {
                stiffness_n_per_m: k,
                damping_n_s_per_m: c,
            },
        })
    }
}

/// The whole table.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Settings {
    /// Where the physics runs. By default, in the world when there is one.
    pub world: WorldLink,
    /// Seed of the noise generator. By default, 0.
    pub seed: u64,
    /// Physics substeps per cycle. By default, 4 (4 kHz at a 1 kHz loop).
    pub substeps: u32,
    /// Sensor noise.
    pub noise: Noise,
    /// Motor model.
    pub motor: MotorSettings,
    /// Time the clutch takes to engage or release `[s]`. By default, 0.05.
    pub clutch_time_s: f64,
    /// |θ| within which the clutch can switch `[rad]`. By default, the host's interlock band
    /// [`pbt_model::CLUTCH_TOLERANCE_RAD`].
    pub clutch_tolerance_rad: f64,
    /// Viscous friction of the θ joint `[N·m·s/rad]`. By default, 0.5.
    pub joint_friction_nm_s_per_rad: f64,
    /// What a contact does (the world process reads the first module's).
    pub contact: ContactSettings,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            world: WorldLink::Auto,
            seed: 0,
            substeps: 4,
            noise: Noise::default(),
            motor: MotorSettings::default(),
            clutch_time_s: 0.05,
            clutch_tolerance_rad: pbt_model::CLUTCH_TOLERANCE_RAD,
            joint_friction_nm_s_per_rad: 0.5,
            contact: ContactSettings::default(),
        }
    }
}
