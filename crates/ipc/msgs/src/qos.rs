//! Quality of service of every topic, fixed in one place.
//!
//! Whoever creates an iceoryx2 service fixes its settings, and a later opener must ask for no
//! more than that. Every pbt process therefore builds its services from these constants (through
//! `pbt-ipc`), so the order in which processes start never matters.

/// How a topic treats samples a reader has not taken yet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Delivery {
    /// State: a reader wants the newest value. The buffer overwrites the oldest sample, and a late
    /// reader receives the newest one from the history.
    LatestValue,
    /// Commands and events: every sample counts. The buffer never overwrites; a sample that finds
    /// a full buffer is not delivered to that reader, the sender learns it from the send report
    /// and the reader from the gap in the sequence numbers.
    Lossless,
}

/// Settings of one publish-subscribe topic (and of its companion wake-up event service).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Qos {
    /// Overwrite (latest value) or never overwrite (lossless).
    pub delivery: Delivery,
    /// Samples a publisher keeps for subscribers that connect later.
    pub history: usize,
    /// Samples a subscriber can hold per publisher before it reads them.
    pub subscriber_buffer: usize,
    /// The most a reader of every sample (the logger, the recorder, a bridge's relay, `pbt
    /// echo`) may ask for instead: the service's maximum. Every publisher's shared memory holds
    /// `max_subscribers × (this + subscriber_borrowed)` samples, so it stays small but where it
    /// buys a stall's worth of samples on a stream that must reach such readers whole.
    pub subscriber_max_buffer: usize,
    /// Samples a subscriber may hold at once (borrowed, not yet dropped).
    pub subscriber_borrowed: usize,
    /// Samples a publisher may loan at once.
    pub publisher_loans: usize,
    /// Publishers at once, dead-but-not-cleaned ones included.
    pub max_publishers: usize,
    /// Subscribers at once.
    pub max_subscribers: usize,
    /// Nodes that may open the service at once (introspection tools count too).
    pub max_nodes: usize,
    /// Publishers also notify an iceoryx2 event service of the same name after each send, so that
    /// sleeping readers (WaitSet, `wait_for_sample`) wake up.
    pub wake: bool,
}

/// State topics (module state, kinematics, dynamics): the newest sample wins.
///
/// The buffer still holds 32 samples (32 ms at 1 kHz): `Subscriber::latest` drains it and returns
/// the newest (latest-value reading is unchanged), while a reader that wants every sample (the
/// rerun logger, `pbt hz`) survives a 32 ms scheduling stall instead of 2 ms without a gap.
pub const LATEST_VALUE: Qos = Qos {
    delivery: Delivery::LatestValue,
    history: 1,
    subscriber_buffer: 32,
    subscriber_max_buffer: 32,
    subscriber_borrowed: 2,
    publisher_loans: 2,
    max_publishers: 4,
    max_subscribers: 16,
    max_nodes: 32,
    wake: true,
};

/// Command topics: nothing is overwritten, losses are visible on both sides.
pub const LOSSLESS: Qos = Qos {
    delivery: Delivery::Lossless,
    history: 0,
    subscriber_buffer: 32,
    subscriber_max_buffer: 32,
    subscriber_borrowed: 4,
    publisher_loans: 2,
    max_publishers: 4,
    max_subscribers: 8,
    max_nodes: 24,
    wake: true,
};

/// Trajectory segments: lossless with room for a whole planned trajectory.
pub const TRAJECTORY: Qos = Qos {
    subscriber_buffer: 64,
    subscriber_max_buffer: 64,
    ..LOSSLESS
};

/// Module states: latest value for the control loops (32 samples, as [`LATEST_VALUE`]), and
/// 256 (a quarter of a second at 1 kHz) for the readers of every sample: a logger, a recorder or
/// a bridge's relay starved by a loaded machine catches up instead of losing states. 1.25 MB
/// of shared memory per publisher (16 × 258 × 304 B).
pub const STATE_STREAM: Qos = Qos {
    subscriber_max_buffer: 256,
    ..LATEST_VALUE
};

/// Heartbeats: one publisher per node of the arm, newest sample per node.
pub const HEARTBEAT: Qos = Qos {
    max_publishers: 32,
    max_nodes: 48,
    ..LATEST_VALUE
};

/// Events: every node may publish; lossless, a late reader gets the last few.
pub const EVENTS: Qos = Qos {
    delivery: Delivery::Lossless,
    history: 4,
    subscriber_buffer: 64,
    subscriber_max_buffer: 64,
    subscriber_borrowed: 4,
    publisher_loans: 2,
    max_publishers: 32,
    max_subscribers: 16,
    max_nodes: 48,
    wake: true,
};

/// Lockstep reports: every participant publishes, the world reads each one (lossless).
pub const LOCKSTEP_DONE: Qos = Qos {
    max_publishers: 32,
    max_nodes: 48,
    ..LOSSLESS
};

/// Settings of one request-response service.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct RpcQos {
    /// Clients at once.
    pub max_clients: usize,
    /// Servers at once.
    pub max_servers: usize,
    /// Requests one client may have in flight.
    pub max_active_requests_per_client: usize,
    /// Responses buffered per request.
    pub max_response_buffer: usize,
    /// Nodes that may open the service at once.
    pub max_nodes: usize,
}

/// The planner's request-response service.
pub const PLANNER: RpcQos = RpcQos {
    max_clients: 8,
    max_servers: 2,
    max_active_requests_per_client: 4,
    max_response_buffer: 4,
    max_nodes: 24,
};

/// Event ids used on the companion event services.
pub mod wake_id {
    /// A publisher sent a sample.
    pub const SAMPLE: usize = 1;
    /// A client sent a request.
    pub const REQUEST: usize = 2;
    /// A server sent a response.
    pub const RESPONSE: usize = 3;
    /// A participant of the service died and was cleaned up.
    pub const PEER_DIED: usize = 4;
    /// Largest id in use.
    pub const MAX: usize = 7;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_qos_is_creatable() {
        // iceoryx2 refuses a history larger than the buffer when overwriting is off.
        for q in [LATEST_VALUE, LOSSLESS, TRAJECTORY, HEARTBEAT, EVENTS] {
            assert!(q.subscriber_buffer >= 1 && q.max_publishers >= 1);
            if q.delivery == Delivery::Lossless {
                assert!(q.history <= q.subscriber_buffer, "{q:?}");
            }
            assert!(q.subscriber_borrowed <= q.subscriber_buffer.max(2), "{q:?}");
            assert!(q.max_nodes >= q.max_publishers, "{q:?}");
        }
    }
}
