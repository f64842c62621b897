//! The X-series control table (XM430-W350, XL430-W250; Protocol 2.0 firmware), with sizes,
//! access and units, from ROBOTIS' e-Manual. Addresses below 64 are EEPROM (written only with
//! torque off), the rest RAM.

/// Model numbers at address 0.
pub mod model {
    /// XM430-W350.
    pub const XM430_W350: u16 = 1020;
    /// XL430-W250.
    pub const XL430_W250: u16 = 1060;
}

/// Who may read and write an item.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// Read only.
    R,
    /// Read and write.
    RW,
}

/// One item of the control table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Item {
    /// Its name in the e-Manual.
    pub name: &'static str,
    /// First address.
    pub address: u16,
    /// Bytes (little-endian; 2- and 4-byte values are signed where the unit says so).
    pub size: u8,
    /// Access.
    pub access: Access,
    /// What one count is, in `unit`; 1 for plain numbers.
    pub scale: f64,
    /// The unit of `raw × scale` ("" for none).
    pub unit: &'static str,
    /// Whether the raw value is signed.
    pub signed: bool,
}

const fn item(
    name: &'static str,
    address: u16,
    size: u8,
    access: Access,
    scale: f64,
    unit: &'static str,
    signed: bool,
) -> Item {
    Item {
        name,
        address,
        size,
        access,
        scale,
        unit,
        signed,
    }
}

use Access::{R, RW};

/// One position count `[rad]`: 4096 counts per turn.
pub const POSITION_RAD: f64 = std::f64::consts::TAU / 4096.0;
/// One velocity count `[rev/min]`.
pub const VELOCITY_RPM: f64 = 0.229;
/// One current count of the XM430-W350 `[mA]`.
pub const CURRENT_MA: f64 = 2.69;

/// Items both models have, in address order (the XM430's current items are in [`XM430_W350`]).
const COMMON: [Item; 44] = [
    item("Model Number", 0, 2, R, 1.0, "", false),
    item("Model Information", 2, 4, R, 1.0, "", false),
    item("Firmware Version", 6, 1, R, 1.0, "", false),
    item("ID", 7, 1, RW, 1.0, "", false),
    item("Baud Rate", 8, 1, RW, 1.0, "", false),
    item("Return Delay Time", 9, 1, RW, 2.0, "µs", false),
    item("Drive Mode", 10, 1, RW, 1.0, "", false),
    item("Operating Mode", 11, 1, RW, 1.0, "", false),
    item("Secondary(Shadow) ID", 12, 1, RW, 1.0, "", false),
    item("Protocol Type", 13, 1, RW, 1.0, "", false),
    item("Homing Offset", 20, 4, RW, POSITION_RAD, "rad", true),
    item(
        "Moving Threshold",
        24,
        4,
        RW,
        VELOCITY_RPM,
        "rev/min",
        false,
    ),
    item("Temperature Limit", 31, 1, RW, 1.0, "°C", false),
    item("Max Voltage Limit", 32, 2, RW, 0.1, "V", false),
    item("Min Voltage Limit", 34, 2, RW, 0.1, "V", false),
    item("PWM Limit", 36, 2, RW, 0.113, "%", false),
    item("Velocity Limit", 44, 4, RW, VELOCITY_RPM, "rev/min", false),
    item("Max Position Limit", 48, 4, RW, POSITION_RAD, "rad", false),
    item("Min Position Limit", 52, 4, RW, POSITION_RAD, "rad", false),
    item("Shutdown", 63, 1, RW, 1.0, "", false),
    item("Torque Enable", 64, 1, RW, 1.0, "", false),
    item("LED", 65, 1, RW, 1.0, "", false),
    item("Status Return Level", 68, 1, RW, 1.0, "", false),
    item("Registered Instruction", 69, 1, R, 1.0, "", false),
    item("Hardware Error Status", 70, 1, R, 1.0, "", false),
    item("Velocity I Gain", 76, 2, RW, 1.0, "", false),
    item("Velocity P Gain", 78, 2, RW, 1.0, "", false),
    item("Position D Gain", 80, 2, RW, 1.0, "", false),
    item("Position I Gain", 82, 2, RW, 1.0, "", false),
    item("Position P Gain", 84, 2, RW, 1.0, "", false),
    item("Feedforward 2nd Gain", 88, 2, RW, 1.0, "", false),
    item("Feedforward 1st Gain", 90, 2, RW, 1.0, "", false),
    item("Bus Watchdog", 98, 1, RW, 20.0, "ms", false),
    item("Goal PWM", 100, 2, RW, 0.113, "%", true),
    item("Goal Velocity", 104, 4, RW, VELOCITY_RPM, "rev/min", true),
    item(
        "Profile Acceleration",
        108,
        4,
        RW,
        214.577,
        "rev/min²",
        false,
    ),
    item(
        "Profile Velocity",
        112,
        4,
        RW,
        VELOCITY_RPM,
        "rev/min",
        false,
    ),
    item("Goal Position", 116, 4, RW, POSITION_RAD, "rad", true),
    item("Realtime Tick", 120, 2, R, 1.0, "ms", false),
    item("Moving", 122, 1, R, 1.0, "", false),
    item("Moving Status", 123, 1, R, 1.0, "", false),
    item("Present PWM", 124, 2, R, 0.113, "%", true),
    item("Present Velocity", 128, 4, R, VELOCITY_RPM, "rev/min", true),
    item("Present Position", 132, 4, R, POSITION_RAD, "rad", true),
];

/// Items after Present Position, both models.
const TAIL: [Item; 4] = [
    item(
        "Velocity Trajectory",
        136,
        4,
        R,
        VELOCITY_RPM,
        "rev/min",
        true,
    ),
    item("Position Trajectory", 140, 4, R, POSITION_RAD, "rad", true),
    item("Present Input Voltage", 144, 2, R, 0.1, "V", false),
    item("Present Temperature", 146, 1, R, 1.0, "°C", false),
];

/// The XM430-W350's own items: it has current control.
const XM430_ONLY: [Item; 3] = [
    item("Current Limit", 38, 2, RW, CURRENT_MA, "mA", false),
    item("Goal Current", 102, 2, RW, CURRENT_MA, "mA", true),
    item("Present Current", 126, 2, R, CURRENT_MA, "mA", true),
];

/// The XL430-W250's own item: a load estimate where the XM430 measures current.
const XL430_ONLY: [Item; 1] = [item("Present Load", 126, 2, R, 0.1, "%", true)];

/// A model's whole table, in address order.
pub fn table(model_number: u16) -> Option<Vec<Item>> {
    let own: &[Item] = match model_number {
        model::XM430_W350 => &XM430_ONLY,
        model::XL430_W250 => &XL430_ONLY,
        _ => return None,
    };
    let mut t: Vec<Item> = COMMON
        .iter()
        .chain(own)
        .chain(TAIL.iter())
        .copied()
        .collect();
    t.sort_by_key(|i| i.address);
    Some(t)
}

/// The item named `name` of a model.
pub fn find(model_number: u16, name: &str) -> Option<Item> {
    table(model_number)?
        .into_iter()
        .find(|i| i.name.eq_ignore_ascii_case(name))
}

impl Item {
    /// The raw value of its little-endian bytes (sign-extended where signed).
    pub fn raw(&self, bytes: &[u8]) -> Option<i64> {
        let n = usize::from(self.size);
        let b = bytes.get(..n)?;
        let mut v: u64 = 0;
        for (k, &x) in b.iter().enumerate() {
            v |= u64::from(x) << (8 * k);
        }
        Some(if self.signed {
            let shift = 64 - 8 * n as u32;
            ((v << shift) as i64) >> shift
        } else {
            v as i64
        })
    }

    /// Its bytes for a raw value (refused when out of its range).
    pub fn bytes(&self, raw: i64) -> Option<Vec<u8>> {
        let bits = 8 * u32::from(self.size);
        let (lo, hi) = if self.signed {
            (-(1i64 << (bits - 1)), (1i64 << (bits - 1)) - 1)
        } else {
            (0, (1i64 << bits) - 1)
        };
        (lo..=hi)
            .contains(&raw)
            .then(|| raw.to_le_bytes()[..usize::from(self.size)].to_vec())
    }

    /// A raw value in the item's unit.
    pub fn to_unit(&self, raw: i64) -> f64 {
        raw as f64 * self.scale
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn items_do_not_overlap_and_values_round_trip() {
        for m in [model::XM430_W350, model::XL430_W250] {
            let t = table(m).unwrap();
            for w in t.windows(2) {
                assert!(w[0].address + u16::from(w[0].size) <= w[1].address, "{w:?}");
            }
        }
        let gp = find(model::XM430_W350, "goal position").unwrap();
        assert_eq!((gp.address, gp.size), (116, 4));
        for v in [-1_048_575i64, -1, 0, 2048, 1_048_575] {
            assert_eq!(gp.raw(&gp.bytes(v).unwrap()), Some(v));
        }
        assert!((gp.to_unit(2048) - std::f64::consts::PI).abs() < 1e-12);
        let id = find(model::XL430_W250, "ID").unwrap();
        assert_eq!(id.bytes(256), None);
        assert!(find(model::XL430_W250, "Goal Current").is_none());
    }
}
