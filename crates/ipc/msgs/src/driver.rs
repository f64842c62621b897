//! The request-response service of a module's driver host, `pbt/<arm>/module/<k>/driver`:
//! hot swap, e-stop reset and status. The host serves it; `pbt driver …` is a client
//! (`pbt_ipc::driver`).

use crate::qos::{RpcQos, LOSSLESS};
use crate::{FixedStr, Header, Message, Qos};
use iceoryx2::prelude::ZeroCopySend;
use serde_json::{json, Value};

/// [`DriverRequest::kind`]: swap the plugin for the one at `path`.
pub const REQUEST_SWAP: u8 = 1;
/// [`DriverRequest::kind`]: release a latched e-stop.
pub const REQUEST_RESET: u8 = 2;
/// [`DriverRequest::kind`]: report the running plugin and counters.
pub const REQUEST_STATUS: u8 = 3;
/// [`DriverRequest::kind`]: release the module's command-source lock, so that the next
/// publisher of module commands takes over (the explicit hand-over).
pub const REQUEST_RELEASE: u8 = 4;

/// A request to a module's driver host.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("pbt::DriverRequest.v1")]
#[repr(C)]
pub struct DriverRequest {
    /// Sequence and send time.
    pub header: Header,
    /// [`REQUEST_SWAP`], [`REQUEST_RESET`], [`REQUEST_STATUS`] or [`REQUEST_RELEASE`].
    pub kind: u8,
    /// Always zero.
    pub pad0: [u8; 7],
    /// Plugin library for a swap (absolute path, or a plugin name such as `sim`).
    pub path: FixedStr<256>,
}

impl Default for DriverRequest {
    fn default() -> Self {
        Self {
            header: Header::default(),
            kind: REQUEST_STATUS,
            pad0: [0; 7],
            path: FixedStr::EMPTY,
        }
    }
}

impl Message for DriverRequest {
    const TYPE_NAME: &'static str = "pbt::DriverRequest.v1";
    const QOS: Qos = LOSSLESS;
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn to_json(&self) -> Value {
        json!({"sequence": self.header.sequence, "kind": self.kind, "path": self.path.as_str()})
    }
}

/// The host's answer.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("pbt::DriverReply.v1")]
#[repr(C)]
pub struct DriverReply {
    /// Sequence and send time.
    pub header: Header,
    /// 1 when the request was carried out.
    pub ok: u8,
    /// Always zero.
    pub pad0: [u8; 7],
    /// Running plugin's name (after a swap: the new one, or the old one if refused).
    pub plugin: FixedStr<32>,
    /// Its version.
    pub version: FixedStr<32>,
    /// What happened, or why not.
    pub message: FixedStr<256>,
    /// Time the loop spent in the cycle-boundary switch `[ns]`.
    pub switch_ns: u64,
    /// Time to load and configure the new plugin off the loop `[ns]`.
    pub prepare_ns: u64,
    /// Swaps done since the host started.
    pub swaps: u64,
    /// Cycle of the switch (or of the answer).
    pub cycle: u64,
    /// Module commands received since the host started.
    pub commands: u64,
    /// Module commands missing in gaps of their sequence since the host started.
    pub commands_missed: u64,
}

impl Message for DriverReply {
    const TYPE_NAME: &'static str = "pbt::DriverReply.v1";
    const QOS: Qos = LOSSLESS;
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn to_json(&self) -> Value {
        json!({
            "ok": self.ok == 1,
            "plugin": self.plugin.as_str(),
            "version": self.version.as_str(),
            "message": self.message.as_str(),
            "switch_ns": self.switch_ns,
            "prepare_ns": self.prepare_ns,
            "swaps": self.swaps,
            "cycle": self.cycle,
            "commands": self.commands,
            "commands_missed": self.commands_missed,
        })
    }
}

/// QoS of the driver service.
pub const DRIVER_RPC: RpcQos = RpcQos {
    max_clients: 4,
    max_servers: 1,
    max_active_requests_per_client: 2,
    max_response_buffer: 2,
    max_nodes: 8,
};
