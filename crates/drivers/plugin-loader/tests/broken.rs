//! Broken plugins are refused with a clear reason while the running one keeps driving.

mod support;

use pbt_plugin_loader::{switch, LoadError, Plugin, PluginPolicy, PrepareError, Preparer};
use pbt_plugin_sdk::{Feedback, Lifecycle, Status};
use support::*;

#[test]
fn wrong_abi_version_is_refused_before_the_table_is_touched() {
    let e = Plugin::load(&lib("testing-wrong-abi")).unwrap_err();
    assert!(matches!(e, LoadError::AbiVersion { found: 999, .. }), "{e}");
    let text = e.to_string();
    assert!(
        text.contains("ABI version 999") && text.contains("rebuild"),
        "{text}"
    );
}

#[test]
fn missing_symbol_is_refused() {
    let e = Plugin::load(&lib("testing-missing-symbol")).unwrap_err();
    assert!(
        matches!(
            e,
            LoadError::MissingSymbol {
                symbol: "pbt_driver_vtable",
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("export_driver!"), "{e}");
}

#[test]
fn a_file_that_is_no_library_is_refused() {
    let dir = std::env::temp_dir().join(format!("pbt-host-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("libnot_a_plugin.so");
    std::fs::write(&f, b"not an ELF file").unwrap();
    let mut policy = PluginPolicy::default();
    policy.allow_dir(&dir);
    let e = Plugin::load_with(&f, &policy).unwrap_err();
    assert!(matches!(e, LoadError::Open { .. }), "{e}");
    let e = Plugin::load(&dir.join("missing.so")).unwrap_err();
    assert!(matches!(e, LoadError::NotFound { .. }), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn panic_in_configure_is_caught_and_refused() {
    let preparer = Preparer::new();
    let pending = preparer.prepare(&lib("testing-panic-configure"), &config());
    let r = pending.wait(WAIT).expect("loader answered");
    match r {
        Err(PrepareError::Configure(e)) => {
            assert_eq!(e.status, Status::PANIC);
            assert!(e.message.contains("deliberate panic in configure"), "{e}");
            assert!(e.message.contains("lib.rs:"), "location in {e}");
        }
        other => panic!("expected a configure panic, got {other:?}"),
    }
}

#[test]
fn panic_in_write_is_caught_and_the_old_driver_takes_back_over() {
    let mut current = running("template");
    let mut fb = Feedback::default();
    current.read(&time(0), &mut fb).unwrap();
    let c = hold(&fb);
    for k in 1..20 {
        current.read(&time(k), &mut fb).unwrap();
        current.write(&time(k), &c).unwrap();
    }
    let before = fb;
    let next = pbt_plugin_loader::prepare_now(&lib("testing-panic-write"), &config()).unwrap();
    let h = handover(&fb, &c, 20);
    let mut old = switch(&mut current, next.instance, &h).expect("switch");
    assert_eq!(current.name(), "testing-panic-write");
    current.read(&time(20), &mut fb).unwrap();
    let e = current.write(&time(20), &c).unwrap_err();
    assert!(
        e.is_panic() && e.message.contains("deliberate panic in write"),
        "{e}"
    );
    assert_eq!(current.state(), Lifecycle::Error);
    // Roll back: the old instance takes over again in the same cycle.
    let h = handover(&fb, &c, 20);
    let failed = switch(&mut current, old, &h);
    let failed = failed.expect("roll back");
    assert_eq!(current.name(), "template");
    old = failed;
    current.write(&time(20), &c).unwrap();
    current.read(&time(21), &mut fb).unwrap();
    for (a, b) in before.motors().iter().zip(fb.motors()) {
        assert!(
            (a.position_rad - b.position_rad).abs() < 0.05,
            "{a:?} {b:?}"
        );
    }
    assert_eq!(old.state(), Lifecycle::Error);
    old.cleanup().unwrap();
}

#[test]
fn a_refused_switch_leaves_the_old_driver_active() {
    let mut current = running("template");
    let mut fb = Feedback::default();
    current.read(&time(0), &mut fb).unwrap();
    let c = hold(&fb);
    // An instance that was never configured cannot take over.
    let plugin = Plugin::load(&lib("template")).unwrap();
    let raw = pbt_plugin_loader::DriverInstance::new(&plugin).unwrap();
    let r = switch(&mut current, raw, &handover(&fb, &c, 1)).unwrap_err();
    let (refused, e) = (r.instance, r.error);
    assert_eq!(e.status, Status::WRONG_STATE, "{e}");
    assert_eq!(refused.state(), Lifecycle::Unconfigured);
    assert_eq!(current.state(), Lifecycle::Active);
    current.read(&time(1), &mut fb).unwrap();
    current.write(&time(1), &c).unwrap();
}
