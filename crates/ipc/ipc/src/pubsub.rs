//! Typed publish-subscribe ports with sequence numbers, gap detection and event waking.

use std::cell::{Cell, RefCell};
use std::fmt;
use std::ops::Deref;
use std::sync::Arc;
use std::time::{Duration, Instant};

use iceoryx2::port::event_id::EventId;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher as IoxPublisher;
use iceoryx2::port::subscriber::Subscriber as IoxSubscriber;
use iceoryx2::prelude::BackpressureStrategy;
use iceoryx2::prelude::{ipc, PortFactory as _};
use iceoryx2::sample::Sample;
use pbt_msgs::qos::{wake_id, Delivery};
use pbt_msgs::{monotonic_ns, Message, Topic};

use crate::error::{OpenError, ReceiveError, SendError};
use crate::node::{DomainRelease, Node};
use crate::services::{self, EventFactory, PubSubFactory};

/// What one send did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SendReport {
    /// The sequence number the sample carried.
    pub sequence: u64,
    /// Subscribers the sample reached.
    pub delivered: usize,
    /// Subscribers of a lossless topic whose buffer was full: they will see a gap. Always 0 on
    /// latest-value topics (overwriting is their contract).
    pub undelivered: usize,
}

/// A typed publisher. Stamps every sample with the next sequence number (from 1) and the
/// monotonic time, and wakes sleeping subscribers when the topic's QoS says so.
pub struct Publisher<T: Message> {
    name: String,
    factory: PubSubFactory<T>,
    port: IoxPublisher<ipc::Service, T, ()>,
    notifier: Option<(EventFactory, Notifier<ipc::Service>)>,
    sequence: Cell<u64>,
    undelivered: Cell<u64>,
    _release: Arc<DomainRelease>,
}

impl<T: Message> fmt::Debug for Publisher<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Publisher")
            .field("topic", &self.name)
            .field("type", &T::TYPE_NAME)
            .field("sequence", &self.sequence.get())
            .finish_non_exhaustive()
    }
}

impl<T: Message> Publisher<T> {
    pub(crate) fn open(node: &Node, topic: &Topic<T>) -> Result<Self, OpenError> {
        Self::open_with(node, topic, false)
    }

    /// `tunnel`: a service a tunnel may have mirrored ([`Node::tunnel_publisher`]).
    fn open_with(node: &Node, topic: &Topic<T>, tunnel: bool) -> Result<Self, OpenError> {
        let name = topic.name().to_string();
        let q = T::QOS;
        let factory = if tunnel {
            services::pubsub_any::<T>(node, &name)?.0
        } else {
            services::pubsub::<T>(node, &name)?
        };
        let port = factory
            .publisher_builder()
            .max_loaned_samples(q.publisher_loans)
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| port_error(&name, "publisher", q.max_publishers, e))?;
        let notifier = if q.wake && !tunnel {
            let events = services::topic_wake_event(node, &name, &q)?;
            let notifier = events
                .notifier_builder()
                .default_event_id(EventId::new(wake_id::SAMPLE))
                .create()
                .map_err(|e| port_error(&name, "notifier", q.max_publishers, e))?;
            Some((events, notifier))
        } else {
            None
        };
        Ok(Self {
            name,
            factory,
            port,
            notifier,
            sequence: Cell::new(0),
            undelivered: Cell::new(0),
            _release: node.release.clone(),
        })
    }

    /// The service name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Sequence number of the last sample sent (0 before the first).
    pub fn sequence(&self) -> u64 {
        self.sequence.get()
    }

    /// Sum of [`SendReport::undelivered`] since the publisher was created.
    pub fn undelivered_total(&self) -> u64 {
        self.undelivered.get()
    }

    /// Subscribers currently registered at the service.
    pub fn subscribers(&self) -> usize {
        self.factory.dynamic_config().number_of_subscribers()
    }

    /// Connects subscribers that arrived since the last send and hands them the history (the
    /// newest sample of a latest-value topic). Sending does this too; a publisher that stops
    /// sending but should still serve late readers calls it now and then.
    pub fn update_connections(&self) -> Result<(), SendError> {
        use iceoryx2::port::update_connections::UpdateConnections as _;
        self.port.update_connections().map_err(|e| SendError::Send {
            service: self.name.clone(),
            cause: Box::new(e),
        })
    }

    /// Sends a copy of `value`, stamped with the next sequence number and the publish time.
    pub fn publish(&self, value: &T) -> Result<SendReport, SendError> {
        self.send(*value, None, |_| {})
    }

    /// Sends a copy of `value`, stamped with the next sequence number and `stamp_ns`
    /// (monotonic, e.g. the measurement time).
    pub fn publish_stamped(&self, value: &T, stamp_ns: u64) -> Result<SendReport, SendError> {
        self.send(*value, Some(stamp_ns), |_| {})
    }

    /// Builds the sample in shared memory: `fill` gets a default value in the loaned sample.
    pub fn publish_with(&self, fill: impl FnOnce(&mut T)) -> Result<SendReport, SendError> {
        self.send(T::default(), None, fill)
    }

    /// Sends `value` with its header as it is — sequence and stamp — for a replay that must
    /// be bit for bit what was recorded; the publisher's own count continues from it.
    pub fn publish_verbatim(&self, value: &T) -> Result<SendReport, SendError> {
        self.send_sample(*value, |_| None)
    }

    fn send(
        &self,
        init: T,
        stamp_ns: Option<u64>,
        fill: impl FnOnce(&mut T),
    ) -> Result<SendReport, SendError> {
        self.send_sample(init, |v| {
            fill(v);
            Some(stamp_ns.unwrap_or_else(monotonic_ns))
        })
    }

    /// Sends `init` after `fill`; a stamp from `fill` means "number and stamp it", `None`
    /// "keep its header".
    fn send_sample(
        &self,
        init: T,
        fill: impl FnOnce(&mut T) -> Option<u64>,
    ) -> Result<SendReport, SendError> {
        let sample = self.port.loan_uninit().map_err(|e| SendError::Loan {
            service: self.name.clone(),
            cause: Box::new(e),
        })?;
        let mut sample = sample.write_payload(init);
        let sequence = match fill(sample.payload_mut()) {
            Some(stamp_ns) => {
                let sequence = self.sequence.get() + 1;
                let header = sample.payload_mut().header_mut();
                header.sequence = sequence;
                header.stamp_ns = stamp_ns;
                sequence
            }
            None => sample.payload().header().sequence,
        };
        self.sequence.set(sequence);
        let delivered = sample.send().map_err(|e| SendError::Send {
            service: self.name.clone(),
            cause: Box::new(e),
        })?;
        let undelivered = if T::QOS.delivery == Delivery::Lossless {
            self.subscribers().saturating_sub(delivered)
        } else {
            0
        };
        self.undelivered
            .set(self.undelivered.get() + undelivered as u64);
        if let Some((events, n)) = &self.notifier {
            // Only sleeping readers have listeners; without any, skip the notifier's own
            // connection bookkeeping. A failed wake-up is not a lost sample: the reader still
            // finds the sample when it looks.
            if events.dynamic_config().number_of_listeners() > 0 {
                let _ = n.notify();
            }
        }
        Ok(SendReport {
            sequence,
            delivered,
            undelivered,
        })
    }
}

/// How a received sample relates to the previous one from the same publisher.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeqStatus {
    /// First sample seen from this publisher (a new or restarted process).
    NewPublisher,
    /// The next sequence number.
    InOrder,
    /// [`Subscriber::latest`] dropped `count` older samples to return the newest (by design).
    Skipped {
        /// Samples dropped unread.
        count: u64,
    },
    /// `missed` samples never arrived (a full buffer on a lossless topic, or overwritten ones).
    Gap {
        /// Samples missing between the previous and this one.
        missed: u64,
    },
    /// The publisher's sequence went backwards: it was restarted with the same port.
    Restarted {
        /// Last sequence number before the restart.
        previous: u64,
    },
}

/// Counters of a [`Subscriber`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SubscriberStats {
    /// Samples taken from the buffer (returned or skipped).
    pub received: u64,
    /// Samples [`Subscriber::latest`] dropped to return the newest.
    pub skipped: u64,
    /// Gaps seen.
    pub gaps: u64,
    /// Samples missing in those gaps.
    pub missed: u64,
    /// Publishers seen (each restart of a publisher process counts again).
    pub publishers_seen: u64,
    /// Sequence restarts on a known publisher.
    pub restarts: u64,
}

/// A received sample, still in shared memory (zero-copy); dereferences to the message.
pub struct Received<T: Message> {
    sample: Sample<ipc::Service, T, ()>,
    status: SeqStatus,
}

impl<T: Message> Received<T> {
    /// How this sample relates to the previous one of its publisher.
    pub fn status(&self) -> SeqStatus {
        self.status
    }

    /// Samples that never arrived right before this one (0 unless [`SeqStatus::Gap`]).
    pub fn missed(&self) -> u64 {
        match self.status {
            SeqStatus::Gap { missed } => missed,
            _ => 0,
        }
    }

    /// The message.
    pub fn value(&self) -> &T {
        self.sample.payload()
    }

    /// The publisher's unique port id (the source of the sample).
    pub fn origin_id(&self) -> u128 {
        self.sample.origin().value()
    }

    /// The publisher's unique port id, hex.
    pub fn origin(&self) -> String {
        format!("{}", self.sample.origin())
    }
}

impl<T: Message> Deref for Received<T> {
    type Target = T;

    fn deref(&self) -> &T {
        self.sample.payload()
    }
}

impl<T: Message> fmt::Debug for Received<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Received")
            .field("status", &self.status)
            .field("value", self.value())
            .finish()
    }
}

/// A sample with its sequence status, before it becomes a [`Received`].
type Taken<T> = (Sample<ipc::Service, T, ()>, SeqStatus);

/// Sequence bookkeeping per publisher port.
#[derive(Debug, Default)]
struct SeqTracker {
    last: Vec<(u128, u64)>,
}

impl SeqTracker {
    const MAX_ORIGINS: usize = 64;

    fn observe(&mut self, origin: u128, seq: u64, stats: &mut SubscriberStats) -> SeqStatus {
        stats.received += 1;
        let Some(entry) = self.last.iter_mut().find(|(o, _)| *o == origin) else {
            if self.last.len() >= Self::MAX_ORIGINS {
                self.last.remove(0);
            }
            self.last.push((origin, seq));
            stats.publishers_seen += 1;
            return SeqStatus::NewPublisher;
        };
        let previous = entry.1;
        entry.1 = seq;
        if seq == previous + 1 {
            SeqStatus::InOrder
        } else if seq > previous {
            stats.gaps += 1;
            stats.missed += seq - previous - 1;
            SeqStatus::Gap {
                missed: seq - previous - 1,
            }
        } else {
            stats.restarts += 1;
            SeqStatus::Restarted { previous }
        }
    }
}

/// A typed subscriber with sequence tracking; optionally wakeable (see
/// [`Node::waking_subscriber`]).
pub struct Subscriber<T: Message> {
    name: String,
    factory: PubSubFactory<T>,
    port: IoxSubscriber<ipc::Service, T, ()>,
    listener: Option<Listener<ipc::Service>>,
    /// Sequence bookkeeping and counters, in one cell (one borrow per sample).
    track: RefCell<(SeqTracker, SubscriberStats)>,
    _release: Arc<DomainRelease>,
}

impl<T: Message> fmt::Debug for Subscriber<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Subscriber")
            .field("topic", &self.name)
            .field("type", &T::TYPE_NAME)
            .field("stats", &self.stats())
            .finish_non_exhaustive()
    }
}

/// Poll interval of [`Subscriber::wait_for_sample`] without a wake-up listener.
const POLL: Duration = Duration::from_micros(100);

impl<T: Message> Subscriber<T> {
    pub(crate) fn open(node: &Node, topic: &Topic<T>, wake: bool) -> Result<Self, OpenError> {
        Self::open_with(node, topic, wake, false, false)
    }

    /// `tunnel`: a service a tunnel may have mirrored ([`Node::tunnel_subscriber`]); the
    /// buffer is then the service's own. `stream`: the deepest buffer the topic allows
    /// ([`pbt_msgs::Qos::subscriber_max_buffer`]), for a reader of every sample.
    fn open_with(
        node: &Node,
        topic: &Topic<T>,
        wake: bool,
        tunnel: bool,
        stream: bool,
    ) -> Result<Self, OpenError> {
        let name = topic.name().to_string();
        let q = T::QOS;
        let (factory, ours) = if tunnel {
            services::pubsub_any::<T>(node, &name)?
        } else {
            (services::pubsub::<T>(node, &name)?, true)
        };
        let builder = factory.subscriber_builder();
        let builder = if ours {
            builder.buffer_size(if stream && !tunnel {
                q.subscriber_max_buffer
            } else {
                q.subscriber_buffer
            })
        } else {
            builder
        };
        let port = builder
            .create()
            .map_err(|e| port_error(&name, "subscriber", q.max_subscribers, e))?;
        let listener = if wake && q.wake && !tunnel {
            let events = services::topic_wake_event(node, &name, &q)?;
            Some(
                events
                    .listener_builder()
                    .create()
                    .map_err(|e| listener_error(node, &name, q.max_subscribers, e))?,
            )
        } else {
            None
        };
        Ok(Self {
            name,
            factory,
            port,
            listener,
            track: RefCell::new((SeqTracker::default(), SubscriberStats::default())),
            _release: node.release.clone(),
        })
    }

    /// The service name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Counters since the subscriber was created.
    pub fn stats(&self) -> SubscriberStats {
        self.track.borrow().1
    }

    /// Publishers currently registered at the service.
    pub fn publishers(&self) -> usize {
        self.factory.dynamic_config().number_of_publishers()
    }

    /// Whether the publisher port `origin` (see [`Received::origin_id`]) is still registered at
    /// the service: a process that ended in order has left, a killed one stays until the next
    /// node's start-up cleans it away.
    pub fn has_publisher(&self, origin: u128) -> bool {
        let mut found = false;
        self.factory.dynamic_config().list_publishers(|p| {
            found = p.publisher_id.value() == origin;
            if found {
                iceoryx2::prelude::CallbackProgression::Stop
            } else {
                iceoryx2::prelude::CallbackProgression::Continue
            }
        });
        found
    }

    /// The wake-up listener, to attach to a WaitSet (`waitset.attach_notification(l)`);
    /// `None` unless the subscriber was made with [`Node::waking_subscriber`].
    pub fn listener(&self) -> Option<&Listener<ipc::Service>> {
        self.listener.as_ref()
    }

    /// Clears pending wake-ups; true when there was a listener to clear.
    fn clear_wakeups(&self) -> bool {
        match &self.listener {
            Some(l) => {
                let _ = l.try_wait(|_| {});
                true
            }
            None => false,
        }
    }

    fn take(&self) -> Result<Option<Taken<T>>, ReceiveError> {
        let sample = self.port.receive().map_err(|e| ReceiveError::Receive {
            service: self.name.clone(),
            cause: Box::new(e),
        })?;
        Ok(sample.map(|s| {
            let (tracker, stats) = &mut *self.track.borrow_mut();
            let status = tracker.observe(s.origin().value(), s.payload().header().sequence, stats);
            (s, status)
        }))
    }

    /// The next sample in arrival order; gaps show in [`Received::status`]. After a wake-up,
    /// call it until it returns `None` (which also re-arms the wake-up).
    pub fn next(&self) -> Result<Option<Received<T>>, ReceiveError> {
        let mut taken = self.take()?;
        // Drained: clear the wake-ups, then look once more, so that a sample whose wake-up was
        // just cleared is not left behind (no syscall on this path without a listener).
        if taken.is_none() && self.clear_wakeups() {
            taken = self.take()?;
        }
        Ok(taken.map(|(sample, status)| Received { sample, status }))
    }

    /// The newest sample, dropping older unread ones (latest-value reading); `None` when
    /// nothing new arrived.
    pub fn latest(&self) -> Result<Option<Received<T>>, ReceiveError> {
        let mut newest: Option<Taken<T>> = None;
        let mut dropped = 0u64;
        loop {
            while let Some(next) = self.take()? {
                if newest.replace(next).is_some() {
                    dropped += 1;
                }
            }
            // As in `next`: clear the wake-ups, then drain once more.
            if !self.clear_wakeups() || !self.port.has_samples().unwrap_or(false) {
                break;
            }
        }
        self.track.borrow_mut().1.skipped += dropped;
        Ok(newest.map(|(sample, status)| {
            let status = match status {
                SeqStatus::InOrder | SeqStatus::Gap { .. } if dropped > 0 => {
                    SeqStatus::Skipped { count: dropped }
                }
                other => other,
            };
            Received { sample, status }
        }))
    }

    /// A copy of the newest value, `None` when nothing new arrived.
    pub fn latest_value(&self) -> Result<Option<T>, ReceiveError> {
        Ok(self.latest()?.map(|r| *r.value()))
    }

    /// Whether a sample is waiting (a poll: a few atomic loads, no system call); a broken
    /// connection reads as none.
    pub fn has_samples(&self) -> bool {
        self.port.has_samples().unwrap_or(false)
    }

    /// Blocks until a sample is ready or `timeout` passed (`Ok(false)`). Sleeps on the wake-up
    /// listener when there is one, otherwise polls every 100 µs.
    pub fn wait_for_sample(&self, timeout: Duration) -> Result<bool, ReceiveError> {
        let deadline = Instant::now() + timeout;
        loop {
            let ready = self.port.has_samples().map_err(|e| ReceiveError::Receive {
                service: self.name.clone(),
                cause: Box::new(e),
            })?;
            if ready {
                return Ok(true);
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(false);
            }
            let left = deadline - now;
            match &self.listener {
                Some(l) => match l.timed_wait(|_| {}, left) {
                    Ok(_) => {}
                    Err(ListenerWaitError::InterruptSignal) => return Ok(false),
                    Err(e) => {
                        return Err(ReceiveError::Wait {
                            service: self.name.clone(),
                            cause: Box::new(e),
                        })
                    }
                },
                None => std::thread::sleep(left.min(POLL)),
            }
        }
    }
}

pub(crate) fn port_error(
    service: &str,
    port: &'static str,
    max: usize,
    e: impl std::error::Error + Send + Sync + 'static,
) -> OpenError {
    if format!("{e:?}").contains("ExceedsMaxSupported") {
        OpenError::Full {
            service: service.to_string(),
            port,
            max,
        }
    } else {
        OpenError::Port {
            service: service.to_string(),
            port,
            cause: Box::new(e),
        }
    }
}

/// The longest path a Unix socket takes (`sun_path` is 108 bytes with its NUL).
const SOCKET_PATH_MAX: usize = 107;

/// [`port_error`] for a wake-up listener: a socket path too long for Unix sockets is named as
/// such (iceoryx2 reports it as a failed resource creation). iceoryx2 names the socket
/// `<root>/<prefix><listener id>.event`, the id a decimal `u128` of about 30 digits.
pub(crate) fn listener_error(
    node: &Node,
    service: &str,
    max: usize,
    e: impl std::error::Error + Send + Sync + 'static,
) -> OpenError {
    if format!("{e:?}").contains("ResourceCreationFailed") {
        let ns = node.namespace();
        let root = crate::node::arm_root(ns);
        let len =
            root.as_os_str().len() + 1 + crate::node::domain_prefix(ns).len() + 30 + ".event".len();
        if len > SOCKET_PATH_MAX {
            return OpenError::SocketPath {
                service: service.to_string(),
                root,
                len,
                max: SOCKET_PATH_MAX,
            };
        }
    }
    port_error(service, "listener", max, e)
}

impl Node {
    /// A publisher on `topic` with the topic type's QoS.
    pub fn publisher<T: Message>(&self, topic: &Topic<T>) -> Result<Publisher<T>, OpenError> {
        Publisher::open(self, topic)
    }

    /// A subscriber on `topic` (polling; see [`Node::waking_subscriber`] for sleeping nodes).
    pub fn subscriber<T: Message>(&self, topic: &Topic<T>) -> Result<Subscriber<T>, OpenError> {
        Subscriber::open(self, topic, false)
    }

    /// A subscriber that can sleep until a sample arrives: it has an iceoryx2 listener on the
    /// topic's wake-up event service ([`Subscriber::wait_for_sample`], or attach
    /// [`Subscriber::listener`] to a WaitSet).
    pub fn waking_subscriber<T: Message>(
        &self,
        topic: &Topic<T>,
    ) -> Result<Subscriber<T>, OpenError> {
        Subscriber::open(self, topic, true)
    }

    /// A subscriber for a reader of every sample (a logger, a recorder, a relay, `pbt echo`):
    /// [`Node::subscriber`] with the deepest buffer the topic allows
    /// ([`pbt_msgs::Qos::subscriber_max_buffer`]: module states hold 256 samples, a stall of a
    /// quarter of a second at 1 kHz). `wake` as for [`Node::waking_subscriber`].
    pub fn stream_subscriber<T: Message>(
        &self,
        topic: &Topic<T>,
        wake: bool,
    ) -> Result<Subscriber<T>, OpenError> {
        Subscriber::open_with(self, topic, wake, false, true)
    }

    /// A subscriber on a service that a tunnel from another machine may have created (a
    /// bridge's relay): opened with the settings the service has, created with `T`'s QoS when
    /// it does not exist yet; it never sleeps.
    pub fn tunnel_subscriber<T: Message>(
        &self,
        topic: &Topic<T>,
    ) -> Result<Subscriber<T>, OpenError> {
        Subscriber::open_with(self, topic, false, true, true)
    }

    /// A publisher on a service that a tunnel may have created (see
    /// [`Node::tunnel_subscriber`]); it wakes no sleeping reader.
    pub fn tunnel_publisher<T: Message>(
        &self,
        topic: &Topic<T>,
    ) -> Result<Publisher<T>, OpenError> {
        Publisher::open_with(self, topic, true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tracker_classifies_sequences() {
        let mut t = SeqTracker::default();
        let mut s = SubscriberStats::default();
        assert_eq!(t.observe(7, 1, &mut s), SeqStatus::NewPublisher);
        assert_eq!(t.observe(7, 2, &mut s), SeqStatus::InOrder);
        assert_eq!(t.observe(7, 5, &mut s), SeqStatus::Gap { missed: 2 });
        assert_eq!(
            t.observe(7, 1, &mut s),
            SeqStatus::Restarted { previous: 5 }
        );
        assert_eq!(t.observe(9, 1, &mut s), SeqStatus::NewPublisher);
        assert_eq!(
            s,
            SubscriberStats {
                received: 5,
                skipped: 0,
                gaps: 1,
                missed: 2,
                publishers_seen: 2,
                restarts: 1
            }
        );
    }
}
