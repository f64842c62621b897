//! The wrist's small unit as the host describes it, with a plugin table.

use pbt_plugin_sdk::{ModuleDescription, MotorDescription, MotorRole};

/// The paper's small (wrist) unit: three XM430-W350, r_lin = 2, r_rev = 1.
pub fn small_unit() -> ModuleDescription {
    let motor = |role| MotorDescription {
        role,
        model: "XM430-W350".to_string(),
        gear_ratio: 353.5,
        rated_torque_nm: 4.1,
        peak_torque_nm: 4.1,
        rated_speed_rad_s: 4.8,
        torque_constant_nm_per_a: 1.78,
        bus: None,
        id: None,
    };
    let mut d = ModuleDescription::example_large();
    d.l = 0.05;
    d.t = 0.03;
    d.mass = 0.5;
    d.radius = 0.02;
    d.r_lin = 2.0;
    d.r_rev = 1.0;
    d.theta0 = 0.3;
    d.motors = vec![
        motor(MotorRole::Base),
        motor(MotorRole::Linear),
        motor(MotorRole::Bending),
    ];
    d.rate_hz = Some(1000.0);
    d
}

/// `own` (the plugin's table) with the small unit's `[pbt.module]`.
pub fn config_text(own: &str) -> String {
    format!("{own}\n{}", small_unit().to_config_text())
}
