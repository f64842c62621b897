//! The SDK's plugin conformance suite on the built shared library, on simulated servos behind a
//! pseudo-terminal (`port = "sim"`, 4 Mbps).

mod common;

#[test]
fn dynamixel_passes_the_conformance_suite() {
    let lib = pbt_plugin_loader::built_plugin("dynamixel").unwrap_or_else(|e| panic!("{e}"));
    let config = common::config_text("port = \"sim\"\nbaud = 4000000\n");
    pbt_plugin_loader::conformance::Suite::new(&lib, &config)
        .run()
        .assert_passed();
}
