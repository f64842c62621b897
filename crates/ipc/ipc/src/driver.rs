//! The client side of a module's driver service (`pbt/<arm>/module/<k>/driver`): hot swap,
//! e-stop reset and status, as `pbt driver swap | reset` uses them.

use std::path::Path;
use std::time::{Duration, Instant};

use pbt_msgs::{DriverReply, DriverRequest, FixedStr, Namespace, REQUEST_RESET, REQUEST_SWAP};

/// Why a request to a driver host failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RequestError {
    /// A name was refused.
    #[error(transparent)]
    Name(#[from] pbt_msgs::NameError),
    /// The IPC node could not be created.
    #[error(transparent)]
    Node(#[from] crate::NodeError),
    /// The service could not be opened.
    #[error(transparent)]
    Open(#[from] crate::OpenError),
    /// Sending failed.
    #[error(transparent)]
    Send(#[from] crate::SendError),
    /// Receiving failed.
    #[error(transparent)]
    Receive(#[from] crate::ReceiveError),
    /// No driver host serves the module.
    #[error(
        "no driver host is running for module {module} of arm {arm} (nothing serves {service})"
    )]
    NoHost {
        /// The arm.
        arm: String,
        /// The module.
        module: usize,
        /// The service name.
        service: String,
    },
    /// No answer in time.
    #[error("driver host of module {module} did not answer within {timeout:?}")]
    Timeout {
        /// The module.
        module: usize,
        /// The wait.
        timeout: std::time::Duration,
    },
    /// The host answered with a refusal.
    #[error("module {module}: {message}")]
    Refused {
        /// The module.
        module: usize,
        /// The host's reason.
        message: String,
    },
}

/// Sends `request` to module `module`'s driver host and waits up to `timeout` for the answer.
pub fn request(
    ns: &Namespace,
    module: usize,
    request: &DriverRequest,
    timeout: Duration,
) -> Result<DriverReply, RequestError> {
    crate::init_logging();
    let topic = ns.module_driver(module)?;
    let node = crate::Node::with_options(
        ns,
        &format!("driver-client-{}", std::process::id()),
        crate::NodeOptions {
            handle_signals: false,
            cleanup_dead_nodes: false,
        },
    )?;
    let client = node.client(&topic)?;
    let t0 = Instant::now();
    while client.servers() == 0 {
        if t0.elapsed() > timeout.min(Duration::from_secs(2)) {
            return Err(RequestError::NoHost {
                arm: ns.arm().to_string(),
                module,
                service: topic.name().to_string(),
            });
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let pending = client.request(request)?;
    let left = timeout.saturating_sub(t0.elapsed());
    match pending.wait(left)? {
        Some(reply) => Ok(*reply),
        None => Err(RequestError::Timeout { module, timeout }),
    }
}

/// Asks module `module`'s driver host to swap to the plugin at `plugin` (a path or a plugin
/// name) and waits for the outcome: `Ok` with the switch statistics once the new plugin
/// drives, [`RequestError::Refused`] with the reason when it was refused (the old one keeps
/// driving). This is what `pbt driver swap --module 2 --plugin path/to/lib.so` calls.
pub fn request_swap(
    ns: &Namespace,
    module: usize,
    plugin: &Path,
    timeout: Duration,
) -> Result<DriverReply, RequestError> {
    let path = if plugin.is_relative() && plugin.exists() {
        std::env::current_dir()
            .map(|d| d.join(plugin))
            .unwrap_or_else(|_| plugin.to_path_buf())
    } else {
        plugin.to_path_buf()
    };
    let req = DriverRequest {
        kind: REQUEST_SWAP,
        path: FixedStr::new(&path.display().to_string()),
        ..DriverRequest::default()
    };
    let reply = request(ns, module, &req, timeout)?;
    if reply.ok == 1 {
        Ok(reply)
    } else {
        Err(RequestError::Refused {
            module,
            message: reply.message.as_str().to_string(),
        })
    }
}

/// Asks module `module`'s driver host to release its command-source lock: the next publisher
/// of module commands takes over.
pub fn request_release(
    ns: &Namespace,
    module: usize,
    timeout: Duration,
) -> Result<DriverReply, RequestError> {
    let req = DriverRequest {
        kind: pbt_msgs::REQUEST_RELEASE,
        ..DriverRequest::default()
    };
    request(ns, module, &req, timeout)
}

/// Asks module `module`'s driver host to release a latched e-stop.
pub fn request_reset(
    ns: &Namespace,
    module: usize,
    timeout: Duration,
) -> Result<DriverReply, RequestError> {
    let req = DriverRequest {
        kind: REQUEST_RESET,
        ..DriverRequest::default()
    };
    request(ns, module, &req, timeout)
}
