//! A simulated CAN bus with simulated MyActuator motors and IO nodes on it.
//!
//! The bus answers the same frames as the real motors, with a reply latency (2 ms by default)
//! and the bus's own serialization (125 µs per frame at 1 Mbit/s). Motors are advanced lazily to
//! each frame's arrival, so nothing runs in the background.
//!
//! Time is a [`SimClock`]: real monotonic time (the plugin with `interface = "sim"`), or virtual
//! time that moves only when someone waits ([`Transport::recv_timeout`] jumps to the next reply)
//! or calls [`SimBus::advance`]: tests run a 1 kHz loop for seconds in milliseconds, the same way
//! every time.
//!
//! ```
//! use pbt_myactuator_protocol::{decode, Address, Message, MotorId, Reply, Request};
//! use pbt_plugin_myactuator_can::sim::{SimBus, SimClock, SimMotorSpec};
//! use pbt_plugin_myactuator_can::transport::Transport;
//! use std::time::Duration;
//!
//! let bus = SimBus::new(SimClock::virtual_time());
//! let id = MotorId::new(1)?;
//! bus.add_motor(SimMotorSpec::x6_40(id));
//! let mut t = bus.transport();
//! t.send(&Request::ReadMultiTurnAngle.encode(Address::Motor(id)))?;
//! let frame = t.recv_timeout(Duration::from_millis(10))?.expect("the motor answers");
//! assert!(matches!(decode(&frame)?, Message::Reply { reply: Reply::MultiTurnAngle { .. }, .. }));
//! assert!(t.now() >= Duration::from_millis(2), "about 2 ms later");
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod motor;
mod remote;

pub use motor::{SimMode, SimMotor, SimMotorSpec};
pub use remote::{RemoteSimTransport, SimBusServer};

use crate::clutch::{io_input_reply_frame, io_reply_frame, parse_io_read, parse_io_request};
use crate::transport::{Transport, TransportError};
use pbt_myactuator_protocol::{decode, Address, Frame, Message};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// The time base of a simulated bus.
#[derive(Debug, Clone)]
pub struct SimClock(ClockKind);

#[derive(Debug, Clone)]
enum ClockKind {
    Virtual(Arc<AtomicU64>),
    Real(Instant),
}

impl SimClock {
    /// Virtual time starting at zero; it moves only when waited on or advanced.
    pub fn virtual_time() -> SimClock {
        SimClock(ClockKind::Virtual(Arc::new(AtomicU64::new(0))))
    }

    /// Real monotonic time from now.
    pub fn real_time() -> SimClock {
        SimClock(ClockKind::Real(Instant::now()))
    }

    /// True for virtual time.
    pub fn is_virtual(&self) -> bool {
        matches!(self.0, ClockKind::Virtual(_))
    }

    /// The time since the clock's start.
    pub fn now(&self) -> Duration {
        match &self.0 {
            ClockKind::Virtual(ns) => Duration::from_nanos(ns.load(Ordering::SeqCst)),
            ClockKind::Real(start) => start.elapsed(),
        }
    }

    /// Moves virtual time forward to `t` (never back); real time only sleeps until `t`.
    pub fn wait_until(&self, t: Duration) {
        match &self.0 {
            ClockKind::Virtual(ns) => {
                let t = u64::try_from(t.as_nanos()).unwrap_or(u64::MAX);
                ns.fetch_max(t, Ordering::SeqCst);
            }
            ClockKind::Real(start) => {
                let now = start.elapsed();
                if t > now {
                    std::thread::sleep(t - now);
                }
            }
        }
    }
}

/// Timing of a simulated bus.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BusTiming {
    /// From a request's arrival to its reply's start `[s]`. By default, 2 ms.
    pub reply_latency: Duration,
    /// Time one 8-byte frame occupies the bus. By default, 125 µs (1 Mbit/s with stuff bits).
    pub frame_time: Duration,
}

impl Default for BusTiming {
    fn default() -> Self {
        BusTiming {
            reply_latency: Duration::from_millis(2),
            frame_time: Duration::from_micros(125),
        }
    }
}

#[derive(Debug, Default, Clone)]
struct SimIoNode {
    outputs: [bool; 8],
    silent: bool,
    /// The clutch wired to this node, with its sensor.
    clutch: Option<SimClutch>,
}

/// A simulated electromagnetic clutch on an IO node's output, seen by a sensor on an input:
/// it reaches the state its output asks for `switch` after the output changed (never, when
/// stuck).
#[derive(Debug, Clone)]
struct SimClutch {
    wiring: SimClutchWiring,
    engaged: bool,
    target: bool,
    changed_at: Duration,
    stuck: bool,
}

/// How a simulated clutch is wired to its IO node (see [`SimBus::add_io_node_with_clutch`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimClutchWiring {
    /// Output channel switching it.
    pub output: u8,
    /// True when an "on" output releases it.
    pub on_releases: bool,
    /// Input channel of its sensor.
    pub input: u8,
    /// True when the sensor reads low while engaged.
    pub sense_active_low: bool,
    /// Time from the output switching to the clutch being there.
    pub switch: Duration,
}

impl SimClutch {
    fn advance(&mut self, now: Duration) {
        if !self.stuck && now.saturating_sub(self.changed_at) >= self.wiring.switch {
            self.engaged = self.target;
        }
    }
}

/// Frames delivered to one host endpoint: (delivery time, frame), in order.
type Inbox = std::collections::VecDeque<(Duration, Frame)>;

/// Who queued a frame for transmission.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Source {
    Host(usize),
    Node(u16),
}

/// A frame waiting for the bus.
#[derive(Debug, Clone, Copy)]
struct Tx {
    ready: Duration,
    seq: u64,
    source: Source,
    frame: Frame,
}

struct Inner {
    clock: SimClock,
    timing: BusTiming,
    motors: BTreeMap<u8, SimMotor>,
    io_nodes: BTreeMap<u16, SimIoNode>,
    inboxes: Vec<Option<Inbox>>,
    seq: u64,
    /// Frames waiting for the bus; each node sends its own in order.
    queue: Vec<Tx>,
    /// The medium is busy until then.
    bus_free: Duration,
    sent: Vec<(Duration, Frame)>,
    log_limit: usize,
}

impl Inner {
    fn enqueue(&mut self, ready: Duration, source: Source, frame: Frame) {
        self.seq += 1;
        self.queue.push(Tx {
            ready,
            seq: self.seq,
            source,
            frame,
        });
    }

    /// The next transmission: (index in the queue, start time). Each node offers the oldest of
    /// its frames; when the bus goes idle, the lowest ID among the offered frames wins, as CAN
    /// arbitration does.
    fn next_tx(&self) -> Option<(usize, Duration)> {
        let is_head = |t: &Tx| {
            !self
                .queue
                .iter()
                .any(|o| o.source == t.source && o.seq < t.seq)
        };
        let heads: Vec<usize> = (0..self.queue.len())
            .filter(|&i| is_head(&self.queue[i]))
            .collect();
        let earliest = heads.iter().map(|&i| self.queue[i].ready).min()?;
        let start = earliest.max(self.bus_free);
        let best = heads
            .into_iter()
            .filter(|&i| self.queue[i].ready <= start)
            .min_by_key(|&i| (self.queue[i].frame.id(), self.queue[i].seq))?;
        Some((best, start))
    }

    /// When the next transmission ends, if one is queued.
    fn next_completion(&self) -> Option<Duration> {
        self.next_tx()
            .map(|(_, start)| start + self.timing.frame_time)
    }

    /// Carries out every transmission that ends by `t`; with `stop_for`, stops as soon as that
    /// endpoint has a frame.
    fn run_until(&mut self, t: Duration, stop_for: Option<usize>) {
        while let Some((i, start)) = self.next_tx() {
            let end = start + self.timing.frame_time;
            if end > t {
                break;
            }
            let tx = self.queue.remove(i);
            self.bus_free = end;
            self.transmitted(end, tx);
            if let Some(e) = stop_for {
                if self
                    .inboxes
                    .get(e)
                    .and_then(Option::as_ref)
                    .is_some_and(|b| !b.is_empty())
                {
                    break;
                }
            }
        }
    }

    /// A frame has crossed the bus at `end`: every other host receives it; addressed motors and
    /// IO nodes act on it and queue their replies.
    fn transmitted(&mut self, end: Duration, tx: Tx) {
        for (k, inbox) in self.inboxes.iter_mut().enumerate() {
            if tx.source == Source::Host(k) {
                continue;
            }
            if let Some(inbox) = inbox {
                inbox.push_back((end, tx.frame));
            }
        }
        if !matches!(tx.source, Source::Host(_)) {
            return;
        }
        let frame = tx.frame;
        let ready = end + self.timing.reply_latency;
        match decode(&frame) {
            Ok(Message::Request { to, request }) => {
                let ids: Vec<u8> = match to {
                    Address::Motor(m) => vec![m.get()],
                    Address::Broadcast => self.motors.keys().copied().collect(),
                };
                for id in ids {
                    let reply = self
                        .motors
                        .get_mut(&id)
                        .and_then(|m| m.handle(end, &request));
                    if let (Some(r), Some(m)) = (reply, self.motors.get(&id)) {
                        let f = r.encode(m.spec().id);
                        self.enqueue(ready, Source::Node(f.id()), f);
                    }
                }
            }
            // Replies from a host, or garbage: nobody answers (as on a real bus).
            Ok(Message::Reply { .. }) => {}
            Err(_) => {
                if let Some(node) = self.io_nodes.get_mut(&frame.id()) {
                    if let Some(channel) = parse_io_read(&frame) {
                        if !node.silent {
                            let level = match node.clutch.as_mut() {
                                Some(c) if c.wiring.input == channel => {
                                    c.advance(end);
                                    c.engaged != c.wiring.sense_active_low
                                }
                                _ => false,
                            };
                            let reply = io_input_reply_frame(frame.id(), channel, level);
                            self.enqueue(ready, Source::Node(reply.id()), reply);
                        }
                    } else if let Some((channel, on)) = parse_io_request(&frame) {
                        if let Some(c) = node.clutch.as_mut() {
                            if c.wiring.output == channel && !node.silent {
                                c.advance(end);
                                let target = on != c.wiring.on_releases;
                                if target != c.target {
                                    c.target = target;
                                    c.changed_at = end;
                                }
                            }
                        }
                        if !node.silent {
                            if let Some(o) = node.outputs.get_mut(usize::from(channel)) {
                                *o = on;
                            }
                            let reply = io_reply_frame(frame.id(), channel, on);
                            self.enqueue(ready, Source::Node(reply.id()), reply);
                        }
                    }
                }
            }
        }
    }

    fn send(&mut self, from: usize, frame: &Frame) {
        let now = self.clock.now();
        self.run_until(now, None);
        if self.sent.len() < self.log_limit {
            self.sent.push((now, *frame));
        }
        self.enqueue(now, Source::Host(from), *frame);
    }

    /// The first frame for `endpoint` delivered by `limit`, carrying out transmissions up to
    /// it (and no further).
    fn pop_due(&mut self, endpoint: usize, limit: Duration) -> Option<(Duration, Frame)> {
        if self.inboxes.get(endpoint)?.as_ref()?.is_empty() {
            self.run_until(limit, Some(endpoint));
        }
        self.inboxes.get_mut(endpoint)?.as_mut()?.pop_front()
    }

    fn catch_up(&mut self) {
        let now = self.clock.now();
        self.run_until(now, None);
    }
}

/// A simulated bus. Cloning gives another handle on the same bus.
#[derive(Clone)]
pub struct SimBus {
    inner: Arc<Mutex<Inner>>,
}

impl SimBus {
    /// An empty bus on `clock`, with [`BusTiming::default`].
    pub fn new(clock: SimClock) -> SimBus {
        SimBus {
            inner: Arc::new(Mutex::new(Inner {
                clock,
                timing: BusTiming::default(),
                motors: BTreeMap::new(),
                io_nodes: BTreeMap::new(),
                inboxes: Vec::new(),
                seq: 0,
                queue: Vec::new(),
                bus_free: Duration::ZERO,
                sent: Vec::new(),
                log_limit: 1_000_000,
            })),
        }
    }

    fn lock(&self) -> MutexGuard<'_, Inner> {
        // A panic while holding the lock leaves consistent data (every update is one step).
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Sets the timing.
    pub fn set_timing(&self, timing: BusTiming) {
        self.lock().timing = timing;
    }

    /// The timing.
    pub fn timing(&self) -> BusTiming {
        self.lock().timing
    }

    /// Puts a motor on the bus (replacing one with the same ID), powered on now.
    pub fn add_motor(&self, spec: SimMotorSpec) {
        let mut g = self.lock();
        let now = g.clock.now();
        g.motors.insert(spec.id.get(), SimMotor::new(spec, now));
    }

    /// Puts an IO node answering at `request_id` on the bus (see [`crate::clutch`]).
    pub fn add_io_node(&self, request_id: u16) {
        self.lock()
            .io_nodes
            .insert(request_id, SimIoNode::default());
    }

    /// Runs `f` on motor `id`, advanced to now; `None` when there is no such motor.
    pub fn motor<R>(&self, id: u8, f: impl FnOnce(&mut SimMotor) -> R) -> Option<R> {
        let mut g = self.lock();
        g.catch_up();
        let now = g.clock.now();
        g.motors.get_mut(&id).map(|m| {
            m.advance(now);
            f(m)
        })
    }

    /// Output `channel` of the IO node at `request_id`.
    pub fn io_output(&self, request_id: u16, channel: u8) -> Option<bool> {
        let mut g = self.lock();
        g.catch_up();
        g.io_nodes
            .get(&request_id)
            .and_then(|n| n.outputs.get(usize::from(channel)).copied())
    }

    /// Puts an IO node at `request_id` on the bus with a clutch on one output and its sensor on
    /// an input (released at first).
    pub fn add_io_node_with_clutch(&self, request_id: u16, wiring: SimClutchWiring) {
        let now = self.lock().clock.now();
        self.lock().io_nodes.insert(
            request_id,
            SimIoNode {
                clutch: Some(SimClutch {
                    wiring,
                    engaged: false,
                    target: false,
                    changed_at: now,
                    stuck: false,
                }),
                ..SimIoNode::default()
            },
        );
    }

    /// Whether the clutch on the IO node at `request_id` is engaged now.
    pub fn io_clutch_engaged(&self, request_id: u16) -> Option<bool> {
        let mut g = self.lock();
        g.catch_up();
        let now = g.clock.now();
        g.io_nodes.get_mut(&request_id).and_then(|n| {
            n.clutch.as_mut().map(|c| {
                c.advance(now);
                c.engaged
            })
        })
    }

    /// Puts the clutch on the IO node at `request_id` where an outside model (the world) says
    /// it is: engaged or released, arrived (its sensor shows it at once).
    pub fn set_io_clutch_engaged(&self, request_id: u16, engaged: bool) {
        let mut g = self.lock();
        g.catch_up();
        if let Some(c) = g
            .io_nodes
            .get_mut(&request_id)
            .and_then(|n| n.clutch.as_mut())
        {
            c.engaged = engaged;
            c.target = engaged;
        }
    }

    /// Makes the clutch on the IO node at `request_id` stay where it is (or move again).
    pub fn set_io_clutch_stuck(&self, request_id: u16, stuck: bool) {
        let mut g = self.lock();
        g.catch_up();
        let now = g.clock.now();
        if let Some(c) = g
            .io_nodes
            .get_mut(&request_id)
            .and_then(|n| n.clutch.as_mut())
        {
            c.advance(now);
            c.stuck = stuck;
        }
    }

    /// Makes the IO node at `request_id` stop (or resume) answering.
    pub fn set_io_silent(&self, request_id: u16, silent: bool) {
        if let Some(n) = self.lock().io_nodes.get_mut(&request_id) {
            n.silent = silent;
        }
    }

    /// The bus's clock.
    pub fn clock(&self) -> SimClock {
        self.lock().clock.clone()
    }

    /// The bus's time.
    pub fn now(&self) -> Duration {
        self.lock().clock.now()
    }

    /// Lets `d` pass: moves virtual time, or sleeps in real time.
    pub fn advance(&self, d: Duration) {
        let clock = self.clock();
        clock.wait_until(clock.now() + d);
    }

    /// Every frame the hosts sent so far, with the time it was sent.
    pub fn sent_frames(&self) -> Vec<(Duration, Frame)> {
        self.lock().sent.clone()
    }

    /// Forgets the sent frames.
    pub fn clear_sent_frames(&self) {
        self.lock().sent.clear();
    }

    /// A new host endpoint on this bus. Every endpoint receives every motor's reply and the
    /// other endpoints' frames, as nodes on a real bus do.
    pub fn transport(&self) -> SimTransport {
        let mut g = self.lock();
        g.inboxes.push(Some(Inbox::new()));
        SimTransport {
            bus: self.clone(),
            endpoint: g.inboxes.len() - 1,
        }
    }
}

/// A host's end of a [`SimBus`].
pub struct SimTransport {
    bus: SimBus,
    endpoint: usize,
}

impl SimTransport {
    /// The bus.
    pub fn bus(&self) -> &SimBus {
        &self.bus
    }
}

impl Drop for SimTransport {
    fn drop(&mut self) {
        if let Some(slot) = self.bus.lock().inboxes.get_mut(self.endpoint) {
            *slot = None;
        }
    }
}

impl Transport for SimTransport {
    fn send(&mut self, frame: &Frame) -> Result<(), TransportError> {
        self.bus.lock().send(self.endpoint, frame);
        Ok(())
    }

    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<Frame>, TransportError> {
        let clock = self.bus.clock();
        let deadline = clock.now() + timeout;
        loop {
            let mut g = self.bus.lock();
            if clock.is_virtual() {
                let r = g.pop_due(self.endpoint, deadline);
                let until = r.as_ref().map_or(deadline, |(t, _)| *t);
                clock.wait_until(until);
                return Ok(r.map(|(_, f)| f));
            }
            let now = clock.now();
            if let Some((_, f)) = g.pop_due(self.endpoint, now) {
                return Ok(Some(f));
            }
            if now >= deadline {
                return Ok(None);
            }
            let next = g.next_completion().map_or(deadline, |t| t.min(deadline));
            drop(g);
            clock.wait_until(next);
        }
    }

    fn try_recv(&mut self) -> Result<Option<Frame>, TransportError> {
        let mut g = self.bus.lock();
        let now = g.clock.now();
        Ok(g.pop_due(self.endpoint, now).map(|(_, f)| f))
    }

    fn now(&self) -> Duration {
        self.bus.clock().now()
    }

    fn name(&self) -> String {
        "sim".to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pbt_myactuator_protocol::{MotorId, Reply, Request};

    fn id(n: u32) -> MotorId {
        MotorId::new(n).unwrap()
    }

    #[test]
    fn replies_arrive_after_the_latency_and_serialize_on_the_bus() {
        let bus = SimBus::new(SimClock::virtual_time());
        for n in 1..=3 {
            bus.add_motor(SimMotorSpec::x6_40(id(n)));
        }
        let mut t = bus.transport();
        for n in 1..=3 {
            t.send(&Request::ReadStatus2.encode(Address::Motor(id(n))))
                .unwrap();
        }
        assert!(
            t.try_recv().unwrap().is_none(),
            "nothing before the latency"
        );
        let mut times = Vec::new();
        while let Some(f) = t.recv_timeout(Duration::from_millis(5)).unwrap() {
            times.push((t.now(), f.id()));
        }
        assert_eq!(
            times.iter().map(|x| x.1).collect::<Vec<_>>(),
            [0x241, 0x242, 0x243]
        );
        // First: 1 request frame + 2 ms + 1 reply frame; the others right behind it on the bus.
        assert_eq!(times[0].0, Duration::from_micros(2250));
        assert_eq!(times[2].0 - times[0].0, Duration::from_micros(250));
    }

    #[test]
    fn requests_and_replies_share_one_medium() {
        let bus = SimBus::new(SimClock::virtual_time());
        bus.add_motor(SimMotorSpec::x6_40(id(1)));
        let mut t = bus.transport();
        // 20 requests hold the bus for 2.5 ms; the first reply, ready at 2.125 ms, waits for it.
        for _ in 0..20 {
            t.send(&Request::ReadStatus2.encode(Address::Motor(id(1))))
                .unwrap();
        }
        let f = t.recv_timeout(Duration::from_millis(10)).unwrap().unwrap();
        assert_eq!(f.id(), 0x241);
        assert_eq!(t.now(), Duration::from_micros(20 * 125 + 125));
        let mut n = 1;
        while t.recv_timeout(Duration::from_millis(10)).unwrap().is_some() {
            n += 1;
        }
        assert_eq!(n, 20);
        // Back to back after the requests: 40 frames in all.
        assert_eq!(
            t.now(),
            Duration::from_micros(40 * 125) + Duration::from_millis(10)
        );
    }

    #[test]
    fn every_endpoint_sees_the_replies_and_the_other_hosts_frames() {
        let bus = SimBus::new(SimClock::virtual_time());
        bus.add_motor(SimMotorSpec::x6_40(id(1)));
        let mut a = bus.transport();
        let mut b = bus.transport();
        a.send(&Request::ReadStatus2.encode(Address::Motor(id(1))))
            .unwrap();
        let seen_b: Vec<u16> =
            std::iter::from_fn(|| b.recv_timeout(Duration::from_millis(5)).unwrap())
                .map(|f| f.id())
                .collect();
        assert_eq!(seen_b, [0x141, 0x241]);
        let seen_a: Vec<u16> = std::iter::from_fn(|| a.try_recv().unwrap())
            .map(|f| f.id())
            .collect();
        assert_eq!(seen_a, [0x241]);
    }

    #[test]
    fn broadcast_is_answered_by_every_motor() {
        let bus = SimBus::new(SimClock::virtual_time());
        bus.add_motor(SimMotorSpec::x6_40(id(1)));
        bus.add_motor(SimMotorSpec::x4_24(id(7)));
        let mut t = bus.transport();
        t.send(&Request::ReadStatus1.encode(Address::Broadcast))
            .unwrap();
        let mut from = Vec::new();
        while let Some(f) = t.recv_timeout(Duration::from_millis(5)).unwrap() {
            match decode(&f).unwrap() {
                Message::Reply {
                    from: m,
                    reply: Reply::Status1(_),
                } => from.push(m.get()),
                other => panic!("{other:?}"),
            }
        }
        assert_eq!(from, [1, 7]);
    }

    #[test]
    fn real_time_bus_waits_for_real() {
        let bus = SimBus::new(SimClock::real_time());
        bus.add_motor(SimMotorSpec::x6_40(id(1)));
        let mut t = bus.transport();
        let start = Instant::now();
        t.send(&Request::ReadStatus2.encode(Address::Motor(id(1))))
            .unwrap();
        let f = t.recv_timeout(Duration::from_secs(5)).unwrap();
        assert!(f.is_some());
        assert!(start.elapsed() >= Duration::from_millis(2));
    }
}
