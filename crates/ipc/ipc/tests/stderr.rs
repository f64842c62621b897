//! `pbt_ipc::say!` keeps the lines of processes sharing one stderr pipe whole.

use std::process::{Command, Stdio};

const LINES: usize = 20_000;

/// Run as a child (`PBT_SAY_CHILD=<id>`): writes `LINES` formatted lines to the shared stderr.
#[test]
fn child_writes_lines() {
    let Ok(id) = std::env::var("PBT_SAY_CHILD") else {
        return;
    };
    for n in 0..LINES {
        pbt_ipc::say!(
            "pbt-test[writer {id}]: line {n} of {LINES}: {}",
            "x".repeat(40)
        );
    }
}

#[test]
fn lines_of_two_processes_writing_at_once_never_interleave() {
    let exe = std::env::current_exe().unwrap();
    let (reader, writer) = std::io::pipe().unwrap();
    let children: Vec<_> = (1..=2)
        .map(|id| {
            Command::new(&exe)
                .args([
                    "--exact",
                    "child_writes_lines",
                    "--nocapture",
                    "--test-threads=1",
                ])
                .env("PBT_SAY_CHILD", id.to_string())
                .stdout(Stdio::null())
                .stderr(writer.try_clone().unwrap())
                .spawn()
                .unwrap()
        })
        .collect();
    drop(writer);
    let text = std::io::read_to_string(reader).unwrap();
    for mut c in children {
        assert!(c.wait().unwrap().success());
    }
    let mut seen = [0usize; 2];
    for line in text.lines().filter(|l| l.contains("pbt-test")) {
        let id: usize = line
            .strip_prefix("pbt-test[writer ")
            .and_then(|r| r.split(']').next())
            .and_then(|d| d.parse().ok())
            .unwrap_or_else(|| panic!("a broken line: {line:?}"));
        let expected = format!(
            "pbt-test[writer {id}]: line {} of {LINES}: {}",
            seen[id - 1],
            "x".repeat(40)
        );
        assert_eq!(line, expected);
        seen[id - 1] += 1;
    }
    assert_eq!(seen, [LINES, LINES]);
}
