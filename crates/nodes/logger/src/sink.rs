//! Where the recording goes: a `.rrd` file, a spawned viewer, a running viewer (or a file and a
//! viewer at once), with the checks that turn rerun's silent failures into clear errors.
//!
//! rerun's own calls succeed in two cases where no data can arrive (measured with 0.36.3):
//! `connect_grpc` returns `Ok` with nothing listening (and dropping the stream then blocks for
//! the flush timeout), and `spawn` returns `Ok` on a machine without a display when a `rerun`
//! executable is on `PATH`. [`open`] therefore probes the viewer's port before connecting, refuses
//! `--spawn` without `DISPLAY`/`WAYLAND_DISPLAY`, and checks that a spawned viewer is alive and
//! listening before it streams to it.

use std::net::{TcpStream, ToSocketAddrs};
use std::path::PathBuf;
use std::str::FromStr;
use std::time::{Duration, Instant};

use rerun::sink::{FileSink, FileSinkOptions, GrpcSink, LogSink};
use rerun::{RecordingStream, RecordingStreamBuilder};

use crate::error::SinkError;

/// The viewer's default address (`rerun` listens there).
pub const DEFAULT_VIEWER_URL: &str = "rerun+http://127.0.0.1:9876/proxy";

/// A live viewer to stream to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Viewer {
    /// Start a viewer (`rerun` on `PATH`) and stream to it.
    Spawn,
    /// Stream to a viewer that is already running at this URL.
    Connect(String),
}

/// Destinations of one recording (at least one).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Sinks {
    /// Write a `.rrd` file.
    pub save: Option<PathBuf>,
    /// Stream to a viewer.
    pub viewer: Option<Viewer>,
    /// End the `.rrd` file with its footer: the manifest of every chunk (where it is, its entity,
    /// its time range per timeline and component), which `rerun rrd verify` requires and readers
    /// use for random access (`RrdReader(…).store()`); a file without it reads only by a full scan
    /// and counts as "legacy" for the SDK. rerun writes it when the file sink is dropped, i.e. when
    /// the last handle of the recording stream goes (the end of [`crate::run::run`]); until then
    /// it keeps the manifest's rows in memory, one per chunk (the logger hands one chunk per entity
    /// and flush to rerun: that grows with the run's length and entities, not with the sample
    /// rate). By default, this is `true`.
    pub footer: bool,
}

impl Default for Sinks {
    fn default() -> Self {
        Self {
            save: None,
            viewer: None,
            footer: true,
        }
    }
}

impl Sinks {
    /// True when the recording goes to a live viewer (then flushes are more frequent).
    pub fn is_live(&self) -> bool {
        self.viewer.is_some()
    }
}

/// What [`open`] set up, for the start-up message.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Opened {
    /// One line per destination ("recording to /abs/run.rrd", "streaming to …").
    pub lines: Vec<String>,
    /// The file, absolute, when saving.
    pub file: Option<PathBuf>,
}

/// Opens the destinations and the recording stream.
pub fn open(
    builder: RecordingStreamBuilder,
    sinks: &Sinks,
) -> Result<(RecordingStream, Opened), SinkError> {
    let mut out: Vec<Box<dyn LogSink>> = Vec::new();
    let mut opened = Opened::default();
    if let Some(path) = &sinks.save {
        let abs = std::path::absolute(path).unwrap_or_else(|_| path.clone());
        if let Some(dir) = abs.parent() {
            if !dir.as_os_str().is_empty() && !dir.is_dir() {
                return Err(SinkError::NoDirectory { path: abs });
            }
        }
        let options = FileSinkOptions {
            write_footer: sinks.footer,
        };
        let sink = FileSink::with_options(&abs, options).map_err(|cause| SinkError::File {
            path: abs.clone(),
            cause,
        })?;
        out.push(Box::new(sink));
        opened.lines.push(format!("recording to {}", abs.display()));
        opened.file = Some(abs);
    }
    match &sinks.viewer {
        None => {}
        Some(Viewer::Connect(url)) => {
            let uri = proxy_uri(url)?;
            probe(url)?;
            out.push(Box::new(GrpcSink::new(uri)));
            opened
                .lines
                .push(format!("streaming to the viewer at {url}"));
        }
        Some(Viewer::Spawn) => {
            let url = spawn_viewer()?;
            let uri = proxy_uri(&url)?;
            out.push(Box::new(GrpcSink::new(uri)));
            opened
                .lines
                .push(format!("streaming to a new viewer at {url}"));
        }
    }
    if out.is_empty() {
        return Err(SinkError::NoDestination);
    }
    let rec = builder
        .set_sinks(out)
        .map_err(|cause| SinkError::Stream { cause })?;
    Ok((rec, opened))
}

fn proxy_uri(url: &str) -> Result<rerun::external::re_uri::ProxyUri, SinkError> {
    rerun::external::re_uri::ProxyUri::from_str(url).map_err(|_| SinkError::BadUrl {
        url: url.to_string(),
    })
}

/// `host:port` of a `rerun+http://host:port/proxy` URL.
fn host_port(url: &str) -> Option<String> {
    let rest = url.split_once("://").map_or(url, |(_, r)| r);
    let hp = rest.split('/').next()?;
    if hp.is_empty() {
        return None;
    }
    Some(if hp.contains(':') {
        hp.to_string()
    } else {
        format!("{hp}:9876")
    })
}

/// Fails unless something accepts TCP connections at the URL's host and port.
pub fn probe(url: &str) -> Result<(), SinkError> {
    let hp = host_port(url).ok_or_else(|| SinkError::BadUrl {
        url: url.to_string(),
    })?;
    let addrs: Vec<_> = hp
        .to_socket_addrs()
        .map_err(|e| SinkError::NoViewer {
            url: url.to_string(),
            cause: std::io::Error::new(e.kind(), format!("cannot resolve {hp}: {e}")),
        })?
        .collect();
    let mut last = std::io::Error::new(std::io::ErrorKind::NotFound, "no address");
    for a in addrs {
        match TcpStream::connect_timeout(&a, Duration::from_secs(1)) {
            Ok(_) => return Ok(()),
            Err(e) => last = std::io::Error::new(e.kind(), format!("{a}: {e}")),
        }
    }
    Err(SinkError::NoViewer {
        url: url.to_string(),
        cause: last,
    })
}

fn display_present() -> bool {
    ["DISPLAY", "WAYLAND_DISPLAY"]
        .iter()
        .any(|v| std::env::var_os(v).is_some_and(|s| !s.is_empty()))
}

use pbt_ipc::process_alive as alive;

fn spawn_viewer() -> Result<String, SinkError> {
    if cfg!(target_os = "linux") && !display_present() {
        return Err(SinkError::NoDisplay);
    }
    // rerun's own wait for the port would debug-assert (panic) in debug builds when the viewer
    // dies before it listens: wait here instead, watching the process.
    let opts = rerun::SpawnOptions {
        wait_for_bind: false,
        hide_welcome_screen: true,
        ..Default::default()
    };
    let info = rerun::spawn(&opts).map_err(|cause| SinkError::NoViewerExecutable { cause })?;
    let url = format!("rerun+http://127.0.0.1:{}/proxy", info.port);
    let Some(pid) = info.child_pid else {
        // An already running viewer on that port took the stream.
        probe(&url)?;
        return Ok(url);
    };
    let died = |what: &str| SinkError::ViewerDied {
        pid,
        what: what.to_string(),
    };
    let until = Instant::now() + Duration::from_secs(15);
    loop {
        if !alive(pid) {
            return Err(died("exited right after starting"));
        }
        if probe(&url).is_ok() {
            break;
        }
        if Instant::now() >= until {
            return Err(died(&format!(
                "does not listen on port {} after 15 s",
                info.port
            )));
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    // A viewer can listen first and fail to open its window a moment later.
    let until = Instant::now() + Duration::from_millis(1500);
    while Instant::now() < until {
        if !alive(pid) {
            return Err(died("exited right after starting"));
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    Ok(url)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn host_and_port_of_urls() {
        assert_eq!(
            host_port(DEFAULT_VIEWER_URL).as_deref(),
            Some("127.0.0.1:9876")
        );
        assert_eq!(
            host_port("rerun+http://viewer/proxy").as_deref(),
            Some("viewer:9876")
        );
        assert_eq!(host_port("rerun+http:///proxy"), None);
    }

    #[test]
    fn connecting_to_nothing_is_a_clear_error() {
        // Port 9 (discard) is closed on CI machines and here.
        let e = probe("rerun+http://127.0.0.1:9/proxy").unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("no rerun viewer is listening"), "{msg}");
        assert!(msg.contains("--save"), "{msg}");
    }

    #[test]
    fn own_process_is_alive() {
        assert!(alive(std::process::id()));
        assert!(!alive(u32::MAX));
    }
}
