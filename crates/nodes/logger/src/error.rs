//! Errors of the logger library.

use std::path::PathBuf;

/// Logging one entity failed inside the rerun SDK.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LogError {
    /// The SDK refused the data of an entity.
    #[error("rerun refused the data of {path}")]
    Rerun {
        /// Entity path.
        path: String,
        /// The SDK's error (one of several rerun error types).
        #[source]
        cause: Box<dyn std::error::Error + Send + Sync>,
    },
    /// The arm's scene could not be read.
    #[error("scene {name}: {reason}")]
    Scene {
        /// The config's `scene`.
        name: String,
        /// Why (file, line and field).
        reason: String,
    },
}

impl LogError {
    pub(crate) fn rerun(path: &str, e: impl std::error::Error + Send + Sync + 'static) -> Self {
        Self::Rerun {
            path: path.to_string(),
            cause: Box::new(e),
        }
    }
}

/// Opening the recording's destination failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SinkError {
    /// `--save` into a folder that does not exist.
    #[error("cannot create the recording {path}: its directory does not exist")]
    NoDirectory {
        /// The file.
        path: PathBuf,
    },
    /// `--save` cannot create the file.
    #[error("cannot create the recording {path}")]
    File {
        /// The file.
        path: PathBuf,
        /// The SDK's error.
        #[source]
        cause: rerun::sink::FileSinkError,
    },
    /// `--connect`: nothing listens at the viewer's address.
    #[error(
        "no rerun viewer is listening at {url}; start one with `rerun` (it listens on port \
         9876), or record to a file with --save run.rrd and open it later with `rerun run.rrd`"
    )]
    NoViewer {
        /// The URL given.
        url: String,
        /// What the probe saw (resolving the host, or the last connection attempt).
        #[source]
        cause: std::io::Error,
    },
    /// `--connect`: the URL is not a rerun proxy URL.
    #[error("{url} is not a rerun viewer URL (expected rerun+http://HOST:PORT/proxy)")]
    BadUrl {
        /// The URL given.
        url: String,
    },
    /// `--spawn` without a display: a viewer would start and show nothing.
    #[error(
        "--spawn needs a display, but neither DISPLAY nor WAYLAND_DISPLAY is set: record with \
         --save run.rrd and open it with `rerun run.rrd` where there is a screen, or --connect \
         to a viewer running elsewhere"
    )]
    NoDisplay,
    /// `--spawn`: no `rerun` executable.
    #[error(
        "--spawn: cannot start the rerun viewer; install the viewer of the same version (`pip \
         install rerun-sdk==0.36.3` or `cargo install rerun-cli@0.36.3 --locked`), or use --save"
    )]
    NoViewerExecutable {
        /// The SDK's error.
        #[source]
        cause: rerun::SpawnError,
    },
    /// `--spawn`: the viewer process started but exited or never listened.
    #[error(
        "--spawn: the rerun viewer (pid {pid}) {what}; is there a working display? Use --save \
         run.rrd instead"
    )]
    ViewerDied {
        /// Process id of the viewer.
        pid: u32,
        /// What went wrong.
        what: String,
    },
    /// No destination was given.
    #[error("cannot start the rerun recording: no destination: give --save FILE, --spawn or --connect [URL]")]
    NoDestination,
    /// The SDK refused to create the stream.
    #[error("cannot start the rerun recording")]
    Stream {
        /// The SDK's error.
        #[source]
        cause: rerun::RecordingStreamError,
    },
}

/// Subscribing to the arm's topics failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SubscribeError {
    /// A topic name could not be built (a module number out of range).
    #[error(transparent)]
    Name(#[from] pbt_msgs::NameError),
    /// pbt-ipc could not open a subscriber.
    #[error(transparent)]
    Open(#[from] pbt_ipc::OpenError),
}
