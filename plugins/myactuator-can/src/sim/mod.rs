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
//! use pbt_plugin_myactuator_can::protocol::{decode, Address, Message, MotorId, Reply, Request};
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

use crate::clutch::{io_reply_frame, parse_io_request};
use crate::frame::Frame;
use crate::protocol::{decode, Address, Message};
use crate::transport::{Transport, TransportError};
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
}

struct Inner {
    clock: SimClock,
    timing: BusTiming,
    motors: BTreeMap<u8, SimMotor>,
    io_nodes: BTreeMap<u16, SimIoNode>,
    /// Frames on their way to the host: (delivery time, sequence, frame), sorted.
    inbox: Vec<(Duration, u64, Frame)>,
    seq: u64,
    tx_free: Duration,
    rx_free: Duration,
    sent: Vec<(Duration, Frame)>,
    log_limit: usize,
}

impl Inner {
    fn deliver(&mut self, ready: Duration, frame: Frame) {
        let start = ready.max(self.rx_free);
        let at = start + self.timing.frame_time;
        self.rx_free = at;
        self.seq += 1;
        let key = (at, self.seq);
        let pos = self.inbox.partition_point(|(t, s, _)| (*t, *s) < key);
        self.inbox.insert(pos, (at, self.seq, frame));
    }

    fn send(&mut self, frame: &Frame) {
        let now = self.clock.now();
        if self.sent.len() < self.log_limit {
            self.sent.push((now, *frame));
        }
        let arrive = now.max(self.tx_free) + self.timing.frame_time;
        self.tx_free = arrive;
        let ready = arrive + self.timing.reply_latency;
        match decode(frame) {
            Ok(Message::Request { to, request }) => {
                let ids: Vec<u8> = match to {
                    Address::Motor(m) => vec![m.get()],
                    Address::Broadcast => self.motors.keys().copied().collect(),
                };
                for id in ids {
                    let reply = self
                        .motors
                        .get_mut(&id)
                        .and_then(|m| m.handle(arrive, &request));
                    if let (Some(r), Some(m)) = (reply, self.motors.get(&id)) {
                        let f = r.encode(m.spec().id);
                        self.deliver(ready, f);
                    }
                }
            }
            // Replies from the host, or garbage: nobody answers (as on a real bus).
            Ok(Message::Reply { .. }) => {}
            Err(_) => {
                if let Some(node) = self.io_nodes.get_mut(&frame.id()) {
                    if let Some((channel, on)) = parse_io_request(frame) {
                        if !node.silent {
                            if let Some(o) = node.outputs.get_mut(usize::from(channel)) {
                                *o = on;
                            }
                            let reply = io_reply_frame(frame.id(), channel, on);
                            self.deliver(ready, reply);
                        }
                    }
                }
            }
        }
    }

    fn pop_due(&mut self, limit: Duration) -> Option<(Duration, Frame)> {
        match self.inbox.first() {
            Some((t, _, _)) if *t <= limit => {
                let (t, _, f) = self.inbox.remove(0);
                Some((t, f))
            }
            _ => None,
        }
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
                inbox: Vec::new(),
                seq: 0,
                tx_free: Duration::ZERO,
                rx_free: Duration::ZERO,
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
        let now = g.clock.now();
        g.motors.get_mut(&id).map(|m| {
            m.advance(now);
            f(m)
        })
    }

    /// Output `channel` of the IO node at `request_id`.
    pub fn io_output(&self, request_id: u16, channel: u8) -> Option<bool> {
        self.lock()
            .io_nodes
            .get(&request_id)
            .and_then(|n| n.outputs.get(usize::from(channel)).copied())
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

    /// Every frame the host sent so far, with the time it was sent.
    pub fn sent_frames(&self) -> Vec<(Duration, Frame)> {
        self.lock().sent.clone()
    }

    /// Forgets the sent frames.
    pub fn clear_sent_frames(&self) {
        self.lock().sent.clear();
    }

    /// An endpoint for the host (the driver) on this bus.
    pub fn transport(&self) -> SimTransport {
        SimTransport { bus: self.clone() }
    }

    /// Sends a frame as the host would (for servers that relay frames from elsewhere).
    pub fn host_send(&self, frame: &Frame) {
        self.lock().send(frame);
    }

    /// The next frame for the host due by now, if any.
    pub fn host_poll(&self) -> Option<Frame> {
        let mut g = self.lock();
        let now = g.clock.now();
        g.pop_due(now).map(|(_, f)| f)
    }

    /// When the next frame for the host is due.
    pub fn next_delivery(&self) -> Option<Duration> {
        self.lock().inbox.first().map(|(t, _, _)| *t)
    }
}

/// The host's end of a [`SimBus`].
pub struct SimTransport {
    bus: SimBus,
}

impl SimTransport {
    /// The bus.
    pub fn bus(&self) -> &SimBus {
        &self.bus
    }
}

impl Transport for SimTransport {
    fn send(&mut self, frame: &Frame) -> Result<(), TransportError> {
        self.bus.lock().send(frame);
        Ok(())
    }

    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<Frame>, TransportError> {
        let clock = self.bus.clock();
        let deadline = clock.now() + timeout;
        loop {
            let mut g = self.bus.lock();
            if clock.is_virtual() {
                let r = g.pop_due(deadline);
                let until = r.as_ref().map_or(deadline, |(t, _)| *t);
                clock.wait_until(until);
                return Ok(r.map(|(_, f)| f));
            }
            let now = clock.now();
            if let Some((_, f)) = g.pop_due(now) {
                return Ok(Some(f));
            }
            if now >= deadline {
                return Ok(None);
            }
            let next = g
                .inbox
                .first()
                .map_or(deadline, |(t, _, _)| (*t).min(deadline));
            drop(g);
            clock.wait_until(next);
        }
    }

    fn try_recv(&mut self) -> Result<Option<Frame>, TransportError> {
        let mut g = self.bus.lock();
        let now = g.clock.now();
        Ok(g.pop_due(now).map(|(_, f)| f))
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
    use crate::protocol::{MotorId, Reply, Request};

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
        // First: 1 request frame + 2 ms + 1 reply frame.
        assert_eq!(times[0].0, Duration::from_micros(2250));
        assert_eq!(times[2].0 - times[0].0, Duration::from_micros(250));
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
