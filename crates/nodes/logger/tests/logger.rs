//! End-to-end tests of `pbt-logger` with real processes: a replay publishes a synthetic arm over
//! pbt-ipc from its own process, the logger records it, and the rerun Python SDK of the same
//! version reads the `.rrd` back (`tests/check_rrd.py`).
//!
//! Needs `python3 -m pip install "rerun-sdk[datafusion]==0.36.3"` (in `tools/requirements.txt`);
//! the test fails, not skips, without it.

use std::io::{BufRead, BufReader, Read};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

const LOGGER: &str = env!("CARGO_BIN_EXE_pbt-logger");
const REPLAY: &str = env!("CARGO_BIN_EXE_pbt-logger-replay");

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../..")
}

fn config(name: &str) -> PathBuf {
    workspace().join("configs").join(name)
}

/// A namespace and a temporary directory of their own per test.
fn unique(tag: &str) -> (String, PathBuf) {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    let ns = format!("lg-{tag}-{}-{nanos}", std::process::id());
    let dir = std::env::temp_dir().join(format!("pbt-logger-{ns}"));
    std::fs::create_dir_all(&dir).unwrap();
    (ns, dir)
}

/// A child whose stdout lines arrive on a channel; killed on drop.
struct Proc {
    child: Child,
    lines: mpsc::Receiver<String>,
    seen: Vec<String>,
}

impl Proc {
    fn start(program: &str, args: &[&str]) -> Self {
        let mut child = Command::new(program)
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {program}: {e}"));
        let out = child.stdout.take().unwrap();
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Self {
            child,
            lines,
            seen: Vec::new(),
        }
    }

    /// Waits (watchdog: `timeout`) for a line containing `needle`.
    fn wait_for(&mut self, needle: &str, timeout: Duration) -> String {
        let until = Instant::now() + timeout;
        loop {
            let left = until.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(line) => {
                    self.seen.push(line.clone());
                    if line.contains(needle) {
                        return line;
                    }
                }
                Err(_) => panic!(
                    "no line with {needle:?} within {timeout:?}; saw {:#?}",
                    self.seen
                ),
            }
        }
    }

    /// Sends `SIG<name>` (`INT`, `TERM`, `KILL`).
    fn signal(&self, name: &str) {
        let ok = Command::new("kill")
            .args([&format!("-{name}"), &self.child.id().to_string()])
            .status()
            .is_ok_and(|s| s.success());
        assert!(ok, "kill -{name} failed");
    }

    /// Waits for exit (watchdog: `timeout`); returns the exit code and the remaining lines.
    fn finish(mut self, timeout: Duration) -> (i32, Vec<String>) {
        let until = Instant::now() + timeout;
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                let mut rest = std::mem::take(&mut self.seen);
                while let Ok(l) = self.lines.recv_timeout(Duration::from_millis(200)) {
                    rest.push(l);
                }
                return (status.code().unwrap_or(-1), rest);
            }
            assert!(
                Instant::now() < until,
                "process did not exit within {timeout:?}"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn python_checks(rrd: &Path, published: &Path, summary: &Path) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/check_rrd.py");
    let out = Command::new("python3")
        .arg(&script)
        .args([rrd, published, summary])
        .output()
        .expect(
            "python3 is needed to read the recording back (with rerun-sdk[datafusion]==0.36.3)",
        );
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "check_rrd.py failed:\n{text}");
    println!("{text}");
}

/// `check_footer.py RRD footer|none`: what the rerun Python SDK says about the file's footer.
fn python_footer_checks(rrd: &Path, expect: &str) -> String {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/check_footer.py");
    let out = Command::new("python3")
        .arg(&script)
        .arg(rrd)
        .arg(expect)
        .output()
        .expect(
            "python3 is needed to read the recording back (with rerun-sdk[datafusion]==0.36.3)",
        );
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        out.status.success(),
        "check_footer.py {expect} failed:\n{text}"
    );
    println!("{text}");
    text
}

/// `rerun rrd verify [extra] RRD` (the command the rerun-sdk wheel installs): exit code, output.
fn rerun_verify(rrd: &Path, extra: &[&str]) -> (i32, String) {
    let out = Command::new("rerun")
        .args(["rrd", "verify"])
        .args(extra)
        .arg(rrd)
        .output()
        .expect("the `rerun` command (pip install \"rerun-sdk[datafusion]==0.36.3\") is needed");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.code().unwrap_or(-1), text)
}

/// The byte span of the footer's manifest when the file ends with rerun's stream footer: the last
/// 32 bytes are the manifest's offset and length (u64 LE each), its xxh32 checksum (u32), then
/// `RRF2` `FOOT` and the number of manifests (u32 LE, 1); `None` otherwise.
fn stream_footer(rrd: &Path) -> Option<(u64, u64)> {
    let bytes = std::fs::read(rrd).unwrap();
    let tail = bytes.get(bytes.len().checked_sub(32)?..)?;
    if &tail[20..28] != b"RRF2FOOT" || tail[28..32] != 1u32.to_le_bytes() {
        return None;
    }
    let start = u64::from_le_bytes(tail[0..8].try_into().unwrap());
    let len = u64::from_le_bytes(tail[8..16].try_into().unwrap());
    assert_eq!(
        start + len + 32,
        bytes.len() as u64,
        "the manifest must end where the stream footer starts"
    );
    Some((start, len))
}

/// The file ends with a footer that `rerun rrd verify` accepts and the Python SDK reads as a
/// manifest of every chunk.
fn assert_complete_with_footer(rrd: &Path) {
    let len = std::fs::metadata(rrd).unwrap().len();
    let (start, manifest) = stream_footer(rrd).unwrap_or_else(|| {
        panic!(
            "{} ({len} B) does not end with rerun's stream footer (RRF2 FOOT)",
            rrd.display()
        )
    });
    println!(
        "footer: manifest {manifest} B at {start} + 32 B stream footer, file {len} B ({:.1} %)",
        100.0 * (manifest + 32) as f64 / len as f64
    );
    let (code, text) = rerun_verify(rrd, &[]);
    assert_eq!(code, 0, "rerun rrd verify {}:\n{text}", rrd.display());
    assert!(text.contains("verified without error"), "{text}");
    python_footer_checks(rrd, "footer");
}

fn shm_left(ns: &str) -> Vec<String> {
    pbt_ipc::namespace_files(&pbt_msgs::Namespace::new(ns).expect("test namespace"))
        .into_iter()
        // iceoryx2's per-domain management segment is pbt-ipc's business (and its tests').
        .filter(|p| !p.to_string_lossy().ends_with("global_mgmt"))
        .map(|p| p.display().to_string())
        .collect()
}

struct Recorded {
    ns: String,
    dir: PathBuf,
    rrd: PathBuf,
    published: PathBuf,
    summary_path: PathBuf,
    summary: serde_json::Value,
}

/// Replays `seconds` of a `config_name` arm at `rate` into a logger started with `extra` args
/// (and `--save <dir>/run.rrd`), stopped with SIGINT.
fn record(tag: &str, config_name: &str, seconds: f64, rate: f64, extra: &[&str]) -> Recorded {
    record_until(tag, config_name, seconds, rate, extra, "INT")
}

/// [`record`], stopped with `SIG<stop>` once the replay is done.
fn record_until(
    tag: &str,
    config_name: &str,
    seconds: f64,
    rate: f64,
    extra: &[&str],
    stop: &str,
) -> Recorded {
    record_replaying(tag, config_name, seconds, rate, extra, stop, &[])
}

/// [`record_until`] with `replay_extra` arguments for the replay.
fn record_replaying(
    tag: &str,
    config_name: &str,
    seconds: f64,
    rate: f64,
    extra: &[&str],
    stop: &str,
    replay_extra: &[&str],
) -> Recorded {
    let (ns, dir) = unique(tag);
    let rrd = dir.join("run.rrd");
    let published = dir.join("published.json");
    let cfg = config(config_name);
    let cfg = cfg.to_str().unwrap();
    let mut args = vec![
        "--config",
        cfg,
        "--namespace",
        &ns,
        "--save",
        rrd.to_str().unwrap(),
        "--json",
    ];
    args.extend_from_slice(extra);
    let mut logger = Proc::start(LOGGER, &args);
    logger.wait_for("ready", Duration::from_secs(60));
    let (seconds, rate) = (seconds.to_string(), rate.to_string());
    let mut replay_args = vec![
        "--config",
        cfg,
        "--namespace",
        &ns,
        "--seconds",
        &seconds,
        "--rate",
        &rate,
        "--published",
        published.to_str().unwrap(),
    ];
    replay_args.extend_from_slice(replay_extra);
    let replay = Proc::start(REPLAY, &replay_args);
    let (code, _) = replay.finish(Duration::from_secs(120));
    assert_eq!(code, 0, "replay failed");
    logger.signal(stop);
    let (code, lines) = logger.finish(Duration::from_secs(120));
    assert_eq!(code, 0, "logger failed: {lines:#?}");
    assert!(
        lines
            .iter()
            .any(|l| l.contains(&format!("open it with: rerun {}", rrd.display()))),
        "the logger must say where the recording is and how to open it: {lines:#?}"
    );
    let summary = lines
        .iter()
        .find(|l| l.starts_with('{'))
        .expect("no --json summary")
        .clone();
    let summary_path = dir.join("summary.json");
    std::fs::write(&summary_path, &summary).unwrap();
    Recorded {
        summary: serde_json::from_str(&summary).unwrap(),
        ns,
        dir,
        rrd,
        published,
        summary_path,
    }
}

#[test]
fn replayed_two_module_run_is_recorded_and_reads_back() {
    let r = record("two", "two_module_arm.toml", 3.0, 1000.0, &[]);
    python_checks(&r.rrd, &r.published, &r.summary_path);
    let left = shm_left(&r.ns);
    assert!(left.is_empty(), "shared memory left behind: {left:?}");
    let s = &r.summary["summary"];
    assert_eq!(s["dropped"], 0, "{s}");
    assert!(s["file_bytes"].as_u64().unwrap() > 0);
    // Stopped with SIGINT: the file is complete, footer included (the summary's size too).
    assert!(stream_footer(&r.rrd).is_some(), "no footer");
    assert_eq!(
        s["file_bytes"].as_u64(),
        Some(std::fs::metadata(&r.rrd).unwrap().len())
    );
    let _ = std::fs::remove_dir_all(&r.dir);
}

/// With the simulated world's state on the bus, the recording shows the scene's movable objects
/// where the world moves them and the contacts it reports (read back by the rerun SDK).
#[test]
fn the_worlds_objects_move_and_its_contacts_are_drawn() {
    let r = record_replaying(
        "world",
        "two_module_arm.toml",
        2.0,
        1000.0,
        &[],
        "INT",
        &["--world"],
    );
    let published: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&r.published).unwrap()).unwrap();
    assert!(published["world"].as_u64().unwrap() >= 150, "{published}");
    // The contact lasts 10 % of the run's time; on a loaded machine the replay skips cycles, so
    // only that some world states carried it is certain (the script checks it drawn and cleared).
    assert!(
        published["contact_samples"].as_u64().unwrap() >= 1,
        "{published}"
    );
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/check_world_rrd.py");
    let out = Command::new("python3")
        .arg(&script)
        .args([&r.rrd, &r.published])
        .output()
        .expect("python3 with rerun-sdk[datafusion]==0.36.3");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "check_world_rrd.py failed:\n{text}");
    assert!(
        text.contains("unit 2 upper link ↔ screen (2.0 mm)"),
        "{text}"
    );
    assert_eq!(r.summary["summary"]["dropped"], 0, "{}", r.summary);
    let left = shm_left(&r.ns);
    assert!(left.is_empty(), "shared memory left behind: {left:?}");
    let _ = std::fs::remove_dir_all(&r.dir);
}

/// The default: the `.rrd` ends with rerun's footer. Stopped with SIGTERM (what `pbt launch`
/// sends the logger, last), the file passes `rerun rrd verify` (which requires the footer) and
/// the Python SDK reads it without its "legacy format" warning, through the manifest.
#[test]
fn a_run_stopped_with_sigterm_ends_with_a_footer_rerun_verifies() {
    let r = record_until("foot", "two_module_arm.toml", 1.5, 1000.0, &[], "TERM");
    assert_complete_with_footer(&r.rrd);
    let left = shm_left(&r.ns);
    assert!(left.is_empty(), "shared memory left behind: {left:?}");
    let _ = std::fs::remove_dir_all(&r.dir);
}

/// `--no-footer` (documented in --help): the file has no footer (rerun's verify says so, its
/// tail is the last chunk, not `RRF2 FOOT`), and still reads by a full scan.
#[test]
fn no_footer_flag_writes_a_file_that_reads_by_a_full_scan() {
    let help = Command::new(LOGGER).arg("--help").output().unwrap();
    let help = String::from_utf8_lossy(&help.stdout);
    assert!(help.contains("--no-footer"), "{help}");

    let r = record(
        "nofoot",
        "two_module_arm.toml",
        1.5,
        1000.0,
        &["--no-footer"],
    );
    assert_eq!(stream_footer(&r.rrd), None, "a footer despite --no-footer");
    let (code, text) = rerun_verify(&r.rrd, &[]);
    assert_ne!(
        code, 0,
        "rerun rrd verify passed a file without footer:\n{text}"
    );
    assert!(text.contains("Missing RRD footer"), "{text}");
    let (code, text) = rerun_verify(&r.rrd, &["--check-footers", "false"]);
    assert_eq!(code, 0, "the chunks themselves must verify:\n{text}");
    python_footer_checks(&r.rrd, "none");
    let _ = std::fs::remove_dir_all(&r.dir);
}

/// `--connect` to a running rerun (here `rerun --port P --save FILE`, the receiving end without a
/// window) while also saving: both recordings read back the same.
#[test]
fn streams_to_a_running_viewer_and_saves_at_once() {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .unwrap();
    let (_, vdir) = unique("viewer");
    let received = vdir.join("viewer.rrd");
    // `rerun` from PyPI is a Python wrapper that runs the native viewer as its child: both in
    // a process group of their own, signalled together (a SIGINT to the wrapper alone left the
    // viewer running after the test).
    let mut viewer = Command::new("rerun")
        .args([
            "--port",
            &port.to_string(),
            "--save",
            received.to_str().unwrap(),
        ])
        .process_group(0)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("the `rerun` command (pip install \"rerun-sdk[datafusion]==0.36.3\") is needed");
    let until = Instant::now() + Duration::from_secs(60);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(Instant::now() < until, "rerun did not listen on {port}");
        std::thread::sleep(Duration::from_millis(100));
    }
    let url = format!("rerun+http://127.0.0.1:{port}/proxy");
    let r = record(
        "conn",
        "two_module_arm.toml",
        3.0,
        1000.0,
        &["--connect", &url],
    );
    let group = format!("-{}", viewer.id());
    let _ = Command::new("kill").args(["-INT", "--", &group]).status();
    let group_alive = || {
        Command::new("kill")
            .args(["-0", "--", &group])
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success())
    };
    let until = Instant::now() + Duration::from_secs(60);
    while Instant::now() < until {
        // Reaps the wrapper, so that only live members keep the group.
        let _ = viewer.try_wait();
        if !group_alive() {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    // Whatever of the group is still there after a minute.
    let _ = Command::new("kill")
        .args(["-KILL", "--", &group])
        .stderr(Stdio::null())
        .status();
    let _ = viewer.wait();
    python_checks(&r.rrd, &r.published, &r.summary_path);
    python_checks(&received, &r.published, &r.summary_path);
    // Saved next to a viewer stream (rerun's MultiSink): the file still gets its footer.
    assert_complete_with_footer(&r.rrd);
    let _ = std::fs::remove_dir_all(&r.dir);
    let _ = std::fs::remove_dir_all(&vdir);
}

#[test]
fn spawning_a_viewer_that_cannot_open_a_window_is_a_clear_error() {
    // With `rerun` on PATH the viewer starts and dies (no X server at :99); without it the
    // executable is missing. Either way: exit code 2 and a message, never a panic or a hang.
    let (ns, dir) = unique("badx");
    let out = Command::new(LOGGER)
        .args([
            "--config",
            config("single_large.toml").to_str().unwrap(),
            "--namespace",
            &ns,
        ])
        .arg("--spawn")
        .env("DISPLAY", ":99")
        .env_remove("WAYLAND_DISPLAY")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("pbt-logger: error: --spawn"), "{err}");
    assert!(err.contains("--save"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn connecting_to_an_absent_viewer_is_a_clear_error() {
    let (ns, dir) = unique("noview");
    let start = Instant::now();
    let out = Command::new(LOGGER)
        .args([
            "--config",
            config("single_large.toml").to_str().unwrap(),
            "--namespace",
            &ns,
        ])
        .args(["--connect", "rerun+http://127.0.0.1:9/proxy"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("no rerun viewer is listening at rerun+http://127.0.0.1:9/proxy"),
        "{err}"
    );
    assert!(err.contains("--save run.rrd"), "{err}");
    assert!(
        start.elapsed() < Duration::from_secs(30),
        "must not hang on an absent viewer"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn spawning_without_a_display_is_a_clear_error() {
    let (ns, dir) = unique("nodisp");
    let out = Command::new(LOGGER)
        .args([
            "--config",
            config("single_large.toml").to_str().unwrap(),
            "--namespace",
            &ns,
        ])
        .arg("--spawn")
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("needs a display"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_destination_is_required() {
    let (ns, dir) = unique("nosink");
    let mut child = Command::new(LOGGER)
        .args([
            "--config",
            config("single_large.toml").to_str().unwrap(),
            "--namespace",
            &ns,
        ])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    assert_eq!(child.wait().unwrap().code(), Some(2));
    assert!(
        err.contains("--save run.rrd, --spawn or --connect"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
