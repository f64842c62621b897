//! [`Preparer`]: the one worker thread that loads and configures new plugin instances and
//! disposes of old ones, so the control loop never waits for a copy, a dlopen or a dlclose.

use std::path::{Path, PathBuf};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender, TryRecvError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::error::PrepareError;
use crate::instance::DriverInstance;
use crate::load::Plugin;
use crate::policy::PluginPolicy;

/// A configured (Inactive) instance, ready for [`crate::switch`].
#[derive(Debug)]
pub struct Prepared {
    /// The instance.
    pub instance: DriverInstance,
    /// The plugin file it came from.
    pub path: PathBuf,
    /// Time to copy, map and check the library (near zero when the build was mapped already).
    pub load_time: Duration,
    /// Time `configure` took.
    pub configure_time: Duration,
}

enum Job {
    Prepare {
        path: PathBuf,
        config: String,
        reply: Sender<Result<Prepared, PrepareError>>,
    },
    Dispose(Box<DriverInstance>),
    Flush(Sender<()>),
}

/// A preparation under way; poll it from the loop with [`PendingPrepare::try_take`].
#[derive(Debug)]
pub struct PendingPrepare {
    rx: Receiver<Result<Prepared, PrepareError>>,
}

impl PendingPrepare {
    /// The result once it is there; never blocks.
    pub fn try_take(&self) -> Option<Result<Prepared, PrepareError>> {
        match self.rx.try_recv() {
            Ok(r) => Some(r),
            Err(TryRecvError::Empty) => None,
            Err(TryRecvError::Disconnected) => Some(Err(PrepareError::LoaderGone)),
        }
    }

    /// Waits up to `timeout` for the result.
    pub fn wait(&self, timeout: Duration) -> Option<Result<Prepared, PrepareError>> {
        match self.rx.recv_timeout(timeout) {
            Ok(r) => Some(r),
            Err(RecvTimeoutError::Timeout) => None,
            Err(RecvTimeoutError::Disconnected) => Some(Err(PrepareError::LoaderGone)),
        }
    }
}

/// The loader/disposer thread. One per driver host: threads never grow with swaps.
#[derive(Debug)]
pub struct Preparer {
    tx: Option<Sender<Job>>,
    thread: Option<JoinHandle<()>>,
}

impl Default for Preparer {
    fn default() -> Self {
        Self::new()
    }
}

/// Loads, creates and configures an instance of the plugin at `path` on the calling thread,
/// under the [default policy](PluginPolicy::default).
pub fn prepare_now(path: &Path, config: &str) -> Result<Prepared, PrepareError> {
    prepare_now_with(path, config, &PluginPolicy::default())
}

/// Loads (if `policy` accepts the file), creates and configures an instance of the plugin
/// at `path` on the calling thread.
pub fn prepare_now_with(
    path: &Path,
    config: &str,
    policy: &PluginPolicy,
) -> Result<Prepared, PrepareError> {
    let plugin = Plugin::load_with(path, policy)?;
    let mut instance = DriverInstance::new(&plugin)?;
    let t0 = Instant::now();
    instance
        .configure(config)
        .map_err(PrepareError::Configure)?;
    Ok(Prepared {
        instance,
        path: path.to_path_buf(),
        load_time: plugin.load_time(),
        configure_time: t0.elapsed(),
    })
}

impl Preparer {
    /// Starts the worker thread (`pbt-plugin-loader`); it loads under the
    /// [default policy](PluginPolicy::default), taken now.
    pub fn new() -> Self {
        Self::with_policy(PluginPolicy::default())
    }

    /// Starts the worker thread (`pbt-plugin-loader`); it loads only plugins `policy` accepts.
    pub fn with_policy(policy: PluginPolicy) -> Self {
        let (tx, rx) = mpsc::channel::<Job>();
        let thread = std::thread::Builder::new()
            .name("pbt-plugin-loader".to_string())
            .spawn(move || {
                for job in rx {
                    match job {
                        Job::Prepare {
                            path,
                            config,
                            reply,
                        } => {
                            let r = prepare_now_with(&path, &config, &policy);
                            // A refused instance is dropped here, on this thread.
                            let _ = reply.send(r);
                        }
                        Job::Dispose(mut inst) => {
                            let _ = inst.shutdown();
                            drop(inst);
                        }
                        Job::Flush(done) => {
                            let _ = done.send(());
                        }
                    }
                }
            })
            .ok();
        Self {
            tx: thread.as_ref().map(|_| tx),
            thread,
        }
    }

    /// Starts loading and configuring `path` with `config` on the worker.
    pub fn prepare(&self, path: &Path, config: &str) -> PendingPrepare {
        let (reply, rx) = mpsc::channel();
        let job = Job::Prepare {
            path: path.to_path_buf(),
            config: config.to_string(),
            reply,
        };
        if let Some(tx) = &self.tx {
            let _ = tx.send(job);
        }
        PendingPrepare { rx }
    }

    /// Shuts `instance` down in order (deactivate if active, cleanup), destroys it and, with
    /// the last instance of its library, unloads that — all on the worker. Never blocks.
    pub fn dispose(&self, instance: DriverInstance) {
        let job = Job::Dispose(Box::new(instance));
        match &self.tx {
            Some(tx) => {
                if let Err(mpsc::SendError(Job::Dispose(mut inst))) = tx.send(job) {
                    let _ = inst.shutdown();
                }
            }
            None => {
                if let Job::Dispose(mut inst) = job {
                    let _ = inst.shutdown();
                }
            }
        }
    }

    /// Waits until every job queued so far is done; false on timeout.
    pub fn flush(&self, timeout: Duration) -> bool {
        let (done, rx) = mpsc::channel();
        match &self.tx {
            Some(tx) if tx.send(Job::Flush(done)).is_ok() => rx.recv_timeout(timeout).is_ok(),
            _ => true,
        }
    }
}

impl Drop for Preparer {
    fn drop(&mut self) {
        self.tx.take();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
