//! Our X-series control table against the official SDK's: every item of the `dynamixel-sdk`
//! 4.1.0 package's `xm430_w350.model` and `xl430_w250.model` tables (address, size, name) below
//! the indirect-addressing region (168 on) is in ours, at the same address with the same size,
//! and ours has nothing the SDK does not. (Indirect addressing is not modelled here.)

use pbt_dynamixel_protocol::control_table::{model, table};
use std::process::Command;

fn sdk_table(file: &str) -> Vec<(u16, u8, String)> {
    let script = format!(
        "import os, dynamixel_easy_sdk as d; p = os.path.join(os.path.dirname(d.__file__), 'control_table', '{file}'); print(open(p).read())"
    );
    let out = Command::new(pbt_test_support::python())
        .args(["-c", &script])
        .output()
        .expect("python3 with dynamixel-sdk==4.1.0");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let table = text
        .split("[control table]")
        .nth(1)
        .expect("a [control table] section");
    table
        .lines()
        .skip(2)
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let f: Vec<&str> = l.split('\t').collect();
            (
                f[0].parse().unwrap(),
                f[1].parse().unwrap(),
                f[2].trim().to_string(),
            )
        })
        .filter(|(address, _, _)| *address < 168)
        .collect()
}

#[test]
fn the_x_series_tables_match_the_official_sdk() {
    for (m, file) in [
        (model::XM430_W350, "xm430_w350.model"),
        (model::XL430_W250, "xl430_w250.model"),
    ] {
        let sdk = sdk_table(file);
        let ours = table(m).unwrap();
        assert!(sdk.len() > 40, "{file}: {sdk:?}");
        let mine: Vec<(u16, u8, String)> = ours
            .iter()
            .map(|i| (i.address, i.size, i.name.to_string()))
            .collect();
        assert_eq!(mine, sdk, "{file}");
    }
}
