//! The load policy: only plugin files in allowed directories, reached without a symbolic link,
//! owned by us or root and writable by nobody else, are loaded; copies go to a private 0700
//! directory and none is left behind.

mod support;

use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use pbt_plugin_loader::{
    loader_stats, private_copy_dir, LoadError, Plugin, PluginPolicy, PrepareError, Preparer,
};
use support::*;

/// Tests that load run one at a time, so the private directory and the loader's counters
/// are only changed by the test looking at them.
static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// A fresh directory under `$TMPDIR` with the given mode, removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str, mode: u32) -> Self {
        let p = std::env::temp_dir().join(format!("pbt-policy-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir(&p).unwrap();
        chmod(&p, mode);
        Self(p.canonicalize().unwrap())
    }

    fn path(&self) -> &Path {
        &self.0
    }

    /// A copy of the built plugin `name` in this directory as `file`, mode 0755.
    fn plugin(&self, name: &str, file: &str) -> PathBuf {
        let p = self.0.join(file);
        std::fs::copy(lib(name), &p).unwrap();
        chmod(&p, 0o755);
        p
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn chmod(p: &Path, mode: u32) {
    std::fs::set_permissions(p, std::fs::Permissions::from_mode(mode)).unwrap();
}

fn allowing(dir: &Path) -> PluginPolicy {
    let mut policy = PluginPolicy::default();
    policy.allow_dir(dir);
    policy
}

/// Our effective uid, read from a file we create.
fn my_uid(dir: &TempDir) -> u32 {
    let f = dir.path().join("uid-probe");
    std::fs::write(&f, b"").unwrap();
    let uid = std::fs::metadata(&f).unwrap().uid();
    std::fs::remove_file(&f).unwrap();
    uid
}

#[test]
fn plugins_built_by_cargo_load_under_the_default_policy() {
    let _s = serial();
    let p = Plugin::load_with(&lib("template"), &PluginPolicy::default()).unwrap();
    assert_eq!(p.info().name(), "template");
    let p = Plugin::load(&lib("testing-panic-write")).unwrap();
    assert_eq!(p.info().name(), "testing-panic-write");
}

#[test]
fn a_plugin_outside_the_allowed_directories_is_refused_until_its_directory_is_added() {
    let _s = serial();
    let dir = TempDir::new("outside", 0o755);
    let file = dir.plugin("template", "libpbt_plugin_elsewhere.so");
    let default = PluginPolicy::default();
    match Plugin::load_with(&file, &default) {
        Err(LoadError::OutsideAllowedDirs { path, allowed }) => {
            assert_eq!(path, file);
            assert_eq!(allowed, default.allowed_dirs());
        }
        other => panic!("expected OutsideAllowedDirs, got {other:?}"),
    }
    match Plugin::load(&file) {
        Err(e @ LoadError::OutsideAllowedDirs { .. }) => {
            assert!(e.to_string().contains("allow_dirs"), "{e}")
        }
        other => panic!("Plugin::load must use the default policy, got {other:?}"),
    }
    let policy = allowing(dir.path());
    let p = Plugin::load_with(&file, &policy).unwrap();
    assert_eq!(p.info().name(), "template");
    assert_eq!(p.path(), file);

    let refused = Preparer::new().prepare(&file, &config()).wait(WAIT);
    assert!(
        matches!(
            refused,
            Some(Err(PrepareError::Load(
                LoadError::OutsideAllowedDirs { .. }
            )))
        ),
        "{refused:?}"
    );
    let prepared = Preparer::with_policy(policy.clone())
        .prepare(&file, &config())
        .wait(WAIT)
        .expect("loader answered")
        .unwrap();
    assert_eq!(prepared.instance.name(), "template");
    let now = pbt_plugin_loader::prepare_now_with(&file, &config(), &policy).unwrap();
    assert_eq!(now.instance.name(), "template");
}

#[test]
fn a_group_or_world_writable_plugin_is_refused() {
    let _s = serial();
    let dir = TempDir::new("writable-file", 0o755);
    let file = dir.plugin("template", "libpbt_plugin_writable.so");
    let policy = allowing(dir.path());
    for mode in [0o666, 0o775, 0o757] {
        chmod(&file, mode);
        let e = Plugin::load_with(&file, &policy).unwrap_err();
        match &e {
            LoadError::Writable {
                entry, mode: found, ..
            } => {
                assert_eq!(entry, &file);
                assert_eq!(*found, mode);
            }
            other => panic!("mode {mode:o}: expected Writable, got {other:?}"),
        }
        assert!(e.to_string().contains(&format!("{mode:04o}")), "{e}");
    }
    chmod(&file, 0o755);
    Plugin::load_with(&file, &policy).unwrap();
}

#[test]
fn a_plugin_in_a_world_writable_directory_is_refused() {
    let _s = serial();
    let dir = TempDir::new("writable-dir", 0o777);
    let file = dir.plugin("template", "libpbt_plugin_in_open_dir.so");
    let policy = allowing(dir.path());
    match Plugin::load_with(&file, &policy) {
        Err(LoadError::Writable { path, entry, mode }) => {
            assert_eq!(path, file);
            assert_eq!(entry, dir.path());
            assert_eq!(mode, 0o777);
        }
        other => panic!("expected Writable for the directory, got {other:?}"),
    }
    chmod(dir.path(), 0o755);
    Plugin::load_with(&file, &policy).unwrap();
}

#[test]
fn a_symlink_to_a_plugin_is_refused() {
    let _s = serial();
    let dir = TempDir::new("symlink", 0o755);
    let real = dir.plugin("template", "libpbt_plugin_real.so");
    let link = dir.path().join("libpbt_plugin_link.so");
    std::os::unix::fs::symlink(&real, &link).unwrap();
    let to_build = dir.path().join("libpbt_plugin_link_to_build.so");
    std::os::unix::fs::symlink(lib("template"), &to_build).unwrap();
    let policy = allowing(dir.path());
    for l in [&link, &to_build] {
        match Plugin::load_with(l, &policy) {
            Err(LoadError::Symlink { path }) => assert_eq!(&path, l),
            other => panic!("{}: expected Symlink, got {other:?}", l.display()),
        }
    }
    Plugin::load_with(&real, &policy).unwrap();
}

#[test]
fn a_directory_is_not_a_plugin() {
    let _s = serial();
    let dir = TempDir::new("not-a-file", 0o755);
    let sub = dir.path().join("libpbt_plugin_dir.so");
    std::fs::create_dir(&sub).unwrap();
    match Plugin::load_with(&sub, &allowing(dir.path())) {
        Err(LoadError::NotRegularFile { path }) => assert_eq!(path, sub),
        other => panic!("expected NotRegularFile, got {other:?}"),
    }
}

#[test]
fn a_plugin_or_directory_owned_by_another_user_is_refused() {
    let _s = serial();
    let dir = TempDir::new("owner", 0o755);
    if my_uid(&dir) != 0 {
        eprintln!("skipped: giving a file to another user needs root");
        return;
    }
    let nobody = 65534;
    let file = dir.plugin("template", "libpbt_plugin_foreign.so");
    let policy = allowing(dir.path());
    std::os::unix::fs::chown(&file, Some(nobody), None).unwrap();
    match Plugin::load_with(&file, &policy) {
        Err(LoadError::NotOwned { entry, owner, .. }) => {
            assert_eq!(entry, file);
            assert_eq!(owner, nobody);
        }
        other => panic!("expected NotOwned for the file, got {other:?}"),
    }
    std::os::unix::fs::chown(&file, Some(0), None).unwrap();
    std::os::unix::fs::chown(dir.path(), Some(nobody), None).unwrap();
    match Plugin::load_with(&file, &policy) {
        Err(LoadError::NotOwned { entry, owner, .. }) => {
            assert_eq!(entry, dir.path());
            assert_eq!(owner, nobody);
        }
        other => panic!("expected NotOwned for the directory, got {other:?}"),
    }
    std::os::unix::fs::chown(dir.path(), Some(0), None).unwrap();
    Plugin::load_with(&file, &policy).unwrap();
}

#[test]
fn copies_go_to_a_private_0700_directory_and_none_is_left_behind() {
    let _s = serial();
    let dir = TempDir::new("private", 0o755);
    let policy = allowing(dir.path());
    let before = loader_stats();
    let a = Plugin::load_with(&dir.plugin("template", "libpbt_plugin_a.so"), &policy).unwrap();
    let b = Plugin::load_with(
        &dir.plugin("testing-panic-write", "libpbt_plugin_b.so"),
        &policy,
    )
    .unwrap();
    assert_eq!(loader_stats().copies, before.copies + 2, "two fresh copies");
    assert_eq!(
        (a.info().name(), b.info().name()),
        ("template", "testing-panic-write")
    );

    let private = private_copy_dir().expect("a copy was made");
    let md = std::fs::symlink_metadata(&private).unwrap();
    assert!(md.is_dir());
    assert_eq!(md.mode() & 0o7777, 0o700, "{}", private.display());
    assert_eq!(md.uid(), my_uid(&dir));
    assert!(private.starts_with(std::env::temp_dir()));
    let name = private.file_name().unwrap().to_str().unwrap();
    assert!(name.starts_with("pbt-plugins-"), "{name}");
    assert_ne!(
        name,
        format!("pbt-plugins-{}", md.uid()),
        "name not predictable"
    );
    let left: Vec<_> = std::fs::read_dir(&private).unwrap().collect();
    assert!(left.is_empty(), "copies left behind: {left:?}");
}

#[test]
fn the_same_build_is_mapped_once_and_a_replaced_file_is_mapped_again() {
    let _s = serial();
    let dir = TempDir::new("rebuild", 0o755);
    let policy = allowing(dir.path());
    let file = dir.plugin("template", "libpbt_plugin_dev.so");
    let first = Plugin::load_with(&file, &policy).unwrap();
    let before = loader_stats();
    let again = Plugin::load_with(&file, &policy).unwrap();
    let after = loader_stats();
    assert_eq!(after.copies, before.copies, "same build: no new copy");
    assert_eq!(after.reused, before.reused + 1);
    assert_eq!(again.info().name(), "template");
    // A rebuild as cargo writes it: a new file renamed over the old one.
    let next = dir.plugin("testing-panic-write", "next.so");
    std::fs::rename(&next, &file).unwrap();
    let rebuilt = Plugin::load_with(&file, &policy).unwrap();
    assert_eq!(rebuilt.info().name(), "testing-panic-write");
    assert_eq!(loader_stats().copies, after.copies + 1);
    assert_eq!(
        first.info().name(),
        "template",
        "the old build stays mapped"
    );
}
