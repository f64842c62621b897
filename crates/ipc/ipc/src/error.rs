//! Error types, one per operation.

use std::error::Error as StdError;

/// An error iceoryx2 reported, kept as the [`source`](StdError::source) of ours (iceoryx2 has
/// one error type per call, so it is boxed).
pub type Iox2Error = Box<dyn StdError + Send + Sync>;

/// Why a [`Node`](crate::Node) could not be created (or the nodes of an arm not listed).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum NodeError {
    /// The arm's domain prefix is not a valid iceoryx2 file name.
    #[error("arm {arm}: iceoryx2 refuses the domain prefix {prefix:?}")]
    BadDomain {
        /// The arm name.
        arm: String,
        /// The refused prefix.
        prefix: String,
    },
    /// The node name is not a valid iceoryx2 node name.
    #[error("node name {name:?} is refused by iceoryx2 (at most {max} bytes)")]
    BadNodeName {
        /// The refused name.
        name: String,
        /// Longest name iceoryx2 accepts.
        max: usize,
    },
    /// iceoryx2 could not create the node.
    #[error("cannot create iceoryx2 node {name:?}")]
    Create {
        /// The node name.
        name: String,
        /// iceoryx2's error.
        #[source]
        cause: Iox2Error,
    },
    /// The arm's private iceoryx2 root cannot be made safe (not ours, open to others, a link).
    #[error("arm {arm}: unsafe iceoryx2 root {}: {why}", path.display())]
    UnsafeRoot {
        /// The arm name.
        arm: String,
        /// The folder.
        path: std::path::PathBuf,
        /// What is wrong with it.
        why: String,
    },
    /// The arm's shared management segment belongs to another user.
    #[error("arm {arm}: {} belongs to uid {owner}, not to you (uid {euid}): another user's arm of the same name? Pick another --namespace", path.display())]
    ForeignSegment {
        /// The arm name.
        arm: String,
        /// The segment.
        path: std::path::PathBuf,
        /// Its owner.
        owner: u32,
        /// This process's effective uid.
        euid: u32,
    },
    /// The node list of the arm could not be read.
    #[error("cannot list the nodes of arm {arm}")]
    List {
        /// The arm name.
        arm: String,
        /// iceoryx2's error.
        #[source]
        cause: Iox2Error,
    },
}

/// Why a service or a port (publisher, subscriber, client, server, listener) could not be opened.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum OpenError {
    /// The service carries another version of the same message.
    #[error("incompatible message version on {service}: this process uses {ours}, the service carries {theirs}; run matching pbt builds")]
    IncompatibleVersion {
        /// The service name.
        service: String,
        /// This process's type name, e.g. `pbt::ModuleState.v2`.
        ours: String,
        /// The service's type name, e.g. `pbt::ModuleState.v1`.
        theirs: String,
    },
    /// The service carries a different message type altogether.
    #[error(
        "wrong message type on {service}: this process uses {ours}, the service carries {theirs}"
    )]
    WrongType {
        /// The service name.
        service: String,
        /// This process's type name.
        ours: String,
        /// The service's type name.
        theirs: String,
    },
    /// Same type name, different layout: someone changed a message without bumping its version.
    #[error("incompatible message layout on {service}: {type_name} is {ours_size} bytes (align {ours_align}) here but {theirs_size} bytes (align {theirs_align}) in the service; bump the type's version (pbt::<Name>.v<N>) after a layout change")]
    IncompatibleLayout {
        /// The service name.
        service: String,
        /// The type name both sides use.
        type_name: String,
        /// `size_of` here.
        ours_size: usize,
        /// `align_of` here.
        ours_align: usize,
        /// Size stored in the service.
        theirs_size: usize,
        /// Alignment stored in the service.
        theirs_align: usize,
    },
    /// The service exists with settings this build does not accept (another pbt build made it).
    #[error("{service} exists with settings this build does not accept; was it created by another pbt version?")]
    IncompatibleQos {
        /// The service name.
        service: String,
        /// iceoryx2's error.
        #[source]
        cause: Iox2Error,
    },
    /// Every slot of a port kind is taken.
    #[error("{service}: no free {port} slot (at most {max})")]
    Full {
        /// The service name.
        service: String,
        /// Port kind.
        port: &'static str,
        /// The limit from the QoS.
        max: usize,
    },
    /// The service name is not valid for iceoryx2.
    #[error("service name {service:?} is refused by iceoryx2")]
    BadName {
        /// The refused name.
        service: String,
    },
    /// The service carries other types than ours, and they could not be told apart further.
    #[error("{service}: {what}")]
    IncompatibleTypes {
        /// The service name.
        service: String,
        /// What differs.
        what: &'static str,
    },
    /// Another iceoryx2 failure while opening or creating the service.
    #[error("cannot open or create {service}")]
    Service {
        /// The service name.
        service: String,
        /// iceoryx2's error.
        #[source]
        cause: Iox2Error,
    },
    /// A wake-up listener's Unix socket would need a path longer than Unix sockets allow: it
    /// lives in the arm's root folder and its name holds the arm's name and a 30-digit id.
    #[error(
        "cannot create a listener on {service}: its socket in {root} needs a path of about \
         {len} bytes, more than the {max} a Unix socket takes; use a shorter arm name \
         (namespace) or a shorter PBT_IPC_ROOT"
    )]
    SocketPath {
        /// The service name.
        service: String,
        /// The arm's root folder.
        root: std::path::PathBuf,
        /// The estimated path length `[bytes]`.
        len: usize,
        /// The most a Unix socket path takes `[bytes]`.
        max: usize,
    },
    /// Another iceoryx2 failure while creating a port.
    #[error("cannot create a {port} on {service}")]
    Port {
        /// The service name.
        service: String,
        /// Port kind.
        port: &'static str,
        /// iceoryx2's error.
        #[source]
        cause: Iox2Error,
    },
    /// A signal arrived while opening.
    #[error("interrupted by a signal while opening {service}")]
    Interrupted {
        /// The service name.
        service: String,
    },
}

/// Why a sample, request or response could not be sent.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SendError {
    /// No shared-memory sample could be loaned.
    #[error("cannot loan a sample on {service}")]
    Loan {
        /// The service name.
        service: String,
        /// iceoryx2's error.
        #[source]
        cause: Iox2Error,
    },
    /// Delivery failed.
    #[error("cannot send on {service}")]
    Send {
        /// The service name.
        service: String,
        /// iceoryx2's error.
        #[source]
        cause: Iox2Error,
    },
}

/// Why receiving failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReceiveError {
    /// iceoryx2 failed to receive.
    #[error("cannot receive on {service}")]
    Receive {
        /// The service name.
        service: String,
        /// iceoryx2's error.
        #[source]
        cause: Iox2Error,
    },
    /// Waiting for a wake-up failed.
    #[error("cannot wait for {service}")]
    Wait {
        /// The service name.
        service: String,
        /// iceoryx2's error.
        #[source]
        cause: Iox2Error,
    },
}

/// Why a cycle loop ([`Node::run_cycle`](crate::Node::run_cycle)) ended with an error.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RunError {
    /// The heartbeat publisher could not be opened.
    #[error(transparent)]
    Open(#[from] OpenError),
    /// The heartbeat could not be sent.
    #[error(transparent)]
    Send(#[from] SendError),
    /// The cycle function failed.
    #[error("cycle {cycle} of node {node} failed")]
    Cycle {
        /// The node name.
        node: String,
        /// Cycle index (0-based).
        cycle: u64,
        /// The cycle function's error.
        #[source]
        source: Box<dyn StdError + Send + Sync>,
    },
}

/// Why an introspection command failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum IntrospectError {
    /// No such service in the arm.
    #[error("no topic {topic} in arm {arm} (try `topics`)")]
    NoSuchTopic {
        /// The resolved service name.
        topic: String,
        /// The arm name.
        arm: String,
    },
    /// The topic's type is not one this build can decode.
    #[error("{topic} carries {type_name}, which this build cannot decode")]
    UnknownType {
        /// The service name.
        topic: String,
        /// Its type name.
        type_name: String,
    },
    /// Listing the services failed.
    #[error("cannot list the services of arm {arm}")]
    List {
        /// The arm name.
        arm: String,
        /// iceoryx2's error.
        #[source]
        cause: Iox2Error,
    },
    /// Writing the output failed.
    #[error("cannot write the output")]
    Io(#[from] std::io::Error),
    /// Creating the introspection node failed.
    #[error(transparent)]
    Node(#[from] NodeError),
    /// Opening the topic failed.
    #[error(transparent)]
    Open(#[from] OpenError),
    /// Receiving failed.
    #[error(transparent)]
    Receive(#[from] ReceiveError),
}

/// An error and its sources as one line (`what: why: root cause`), for texts that travel on
/// (a refusal in a reply, a fault text in a module state) where only a string fits.
pub fn error_chain(e: &(dyn StdError + 'static)) -> String {
    std::iter::successors(Some(e), |e| (*e).source())
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join(": ")
}
