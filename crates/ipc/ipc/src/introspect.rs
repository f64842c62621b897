//! Introspection of an arm, as library functions behind `pbt topics`, `pbt echo`, `pbt hz`
//! and `pbt nodes`. Each takes the arm, a writer and options,
//! returns what it printed as data, and ends on its own limits or on SIGINT/SIGTERM.

use std::collections::BTreeMap;
use std::io::Write;
use std::time::{Duration, Instant};

use iceoryx2::prelude::{ipc, MessagingPattern, PortFactory as _};
use iceoryx2::service::static_config::messaging_pattern::MessagingPattern as StaticPattern;
use iceoryx2::service::Service as _;
use pbt_msgs::{Message, Namespace, PlannerReply, PlannerRequest, Topic};
use serde_json::{json, Value};

use crate::error::IntrospectError;
use crate::node::{domain_config, scan, Node, NodeInfo, NodeLife, NodeOptions};
use crate::pubsub::SeqStatus;
use crate::services::{service_name, type_name_of};

use pbt_msgs::{visit_type as dispatch, TypeVisitor as Visitor};

fn introspection_node(ns: &Namespace, what: &str) -> Result<Node, IntrospectError> {
    // Introspection must not remove anything: `nodes --cleanup` does that explicitly.
    let opts = NodeOptions {
        handle_signals: true,
        cleanup_dead_nodes: false,
    };
    Ok(Node::with_options(
        ns,
        &format!("pbt-{what}-{}", std::process::id()),
        opts,
    )?)
}

/// Options of [`topics`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TopicsOptions {
    /// Print JSON (an array) instead of a table.
    pub json: bool,
    /// Also list the wake-up event services that accompany topics. By default, this is `false`.
    pub include_wake_events: bool,
}

/// One service of an arm.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicInfo {
    /// Full service name.
    pub service: String,
    /// Name relative to the arm (`module/2/state`).
    pub topic: String,
    /// `pubsub`, `rpc`, `event` or `blackboard`.
    pub pattern: &'static str,
    /// Payload type name (`request -> response` for rpc, empty for events).
    pub type_name: String,
    /// Publishers, servers or notifiers; `None` when the type is unknown to this build.
    pub senders: Option<usize>,
    /// Subscribers, clients or listeners; `None` when the type is unknown to this build.
    pub receivers: Option<usize>,
    /// Nodes that had the service open when it was listed (this tool not counted).
    pub nodes: usize,
}

struct CountPubSub<'a> {
    node: &'a Node,
    service: &'a str,
}

impl Visitor for CountPubSub<'_> {
    type Output = Option<(usize, usize)>;
    fn visit<T: Message>(self) -> Self::Output {
        let name = service_name(self.service).ok()?;
        let f = self
            .node
            .inner
            .service_builder(&name)
            .publish_subscribe::<T>()
            .open()
            .ok()?;
        let d = f.dynamic_config();
        Some((d.number_of_publishers(), d.number_of_subscribers()))
    }
}

/// The publish-subscribe topics of an arm as (topic relative to the arm, full service name,
/// type name), without opening any (cheap enough to call every few hundred milliseconds).
pub fn pubsub_topics(ns: &Namespace) -> Result<Vec<(String, String, String)>, IntrospectError> {
    let config = domain_config(ns)?;
    let mut out = Vec::new();
    ipc::Service::list(&config, |s| {
        if let StaticPattern::PublishSubscribe(p) = s.static_details.messaging_pattern() {
            let service = s.static_details.name().as_str().to_string();
            let topic = ns.relative(&service).unwrap_or(&service).to_string();
            out.push((
                topic,
                service,
                type_name_of(&p.message_type_details().payload),
            ));
        }
        iceoryx2::prelude::CallbackProgression::Continue
    })
    .map_err(|e| IntrospectError::List {
        arm: ns.arm().to_string(),
        cause: Box::new(e),
    })?;
    out.sort();
    Ok(out)
}

/// The folder of the arm's service configs: its modification time changes when a service is
/// created or removed (one `stat`), so a recorder lists the services again ([`pubsub_topics`],
/// which reads every service and checks its nodes) only then.
pub fn services_dir(ns: &Namespace) -> Result<std::path::PathBuf, IntrospectError> {
    let config = domain_config(ns)?;
    Ok(std::path::PathBuf::from(
        config.global.service_dir().to_string(),
    ))
}

/// Lists the services of an arm with their types and port counts.
pub fn list_topics(
    ns: &Namespace,
    include_wake_events: bool,
) -> Result<Vec<TopicInfo>, IntrospectError> {
    let config = domain_config(ns)?;
    let mut raw = Vec::new();
    ipc::Service::list(&config, |s| {
        let nodes = s.dynamic_details.as_ref().map_or(0, |d| d.nodes.len());
        raw.push((s.static_details, nodes));
        iceoryx2::prelude::CallbackProgression::Continue
    })
    .map_err(|e| IntrospectError::List {
        arm: ns.arm().to_string(),
        cause: Box::new(e),
    })?;
    let node = introspection_node(ns, "topics")?;
    let data_names: Vec<String> = raw
        .iter()
        .filter(|(s, _)| !matches!(s.messaging_pattern(), StaticPattern::Event(_)))
        .map(|(s, _)| s.name().as_str().to_string())
        .collect();
    let mut out = Vec::new();
    for (s, nodes) in raw {
        let service = s.name().as_str().to_string();
        let topic = ns.relative(&service).unwrap_or(&service).to_string();
        let mut info = TopicInfo {
            service: service.clone(),
            topic,
            pattern: "",
            type_name: String::new(),
            senders: None,
            receivers: None,
            nodes,
        };
        match s.messaging_pattern() {
            StaticPattern::PublishSubscribe(p) => {
                info.pattern = "pubsub";
                info.type_name = type_name_of(&p.message_type_details().payload);
                let visitor = CountPubSub {
                    node: &node,
                    service: &service,
                };
                if let Some(Some((p, s))) = dispatch(&info.type_name, visitor) {
                    info.senders = Some(p);
                    info.receivers = Some(s);
                }
            }
            StaticPattern::RequestResponse(r) => {
                info.pattern = "rpc";
                let req = type_name_of(&r.request_message_type_details().payload);
                let resp = type_name_of(&r.response_message_type_details().payload);
                if req == PlannerRequest::TYPE_NAME && resp == PlannerReply::TYPE_NAME {
                    let opened = service_name(&service).ok().and_then(|n| {
                        node.inner
                            .service_builder(&n)
                            .request_response::<PlannerRequest, PlannerReply>()
                            .open()
                            .ok()
                    });
                    if let Some(f) = opened {
                        info.senders = Some(f.dynamic_config().number_of_servers());
                        info.receivers = Some(f.dynamic_config().number_of_clients());
                    }
                }
                info.type_name = format!("{req} -> {resp}");
            }
            StaticPattern::Event(_) => {
                if !include_wake_events && data_names.contains(&service) {
                    continue;
                }
                info.pattern = "event";
                let opened = service_name(&service)
                    .ok()
                    .and_then(|n| node.inner.service_builder(&n).event().open().ok());
                if let Some(f) = opened {
                    info.senders = Some(f.dynamic_config().number_of_notifiers());
                    info.receivers = Some(f.dynamic_config().number_of_listeners());
                }
            }
            _ => info.pattern = "blackboard",
        }
        out.push(info);
    }
    out.sort_by(|a, b| (&a.service, a.pattern).cmp(&(&b.service, b.pattern)));
    Ok(out)
}

fn count(v: Option<usize>) -> String {
    v.map_or("?".to_string(), |n| n.to_string())
}

/// `pbt topics`: prints the arm's services (type, publishers, subscribers) as a table or JSON.
pub fn topics(
    ns: &Namespace,
    out: &mut dyn Write,
    opts: &TopicsOptions,
) -> Result<Vec<TopicInfo>, IntrospectError> {
    let list = list_topics(ns, opts.include_wake_events)?;
    if opts.json {
        let v: Vec<Value> = list
            .iter()
            .map(|t| {
                json!({
                    "service": t.service, "topic": t.topic, "pattern": t.pattern,
                    "type": t.type_name, "publishers": t.senders, "subscribers": t.receivers,
                    "nodes": t.nodes,
                })
            })
            .collect();
        writeln!(out, "{}", Value::Array(v))?;
    } else {
        let w = list.iter().map(|t| t.topic.len()).max().unwrap_or(5).max(5);
        writeln!(
            out,
            "{:<w$}  {:<6}  {:>4}  {:>4}  {:>5}  TYPE",
            "TOPIC", "KIND", "PUB", "SUB", "NODES"
        )?;
        for t in &list {
            writeln!(
                out,
                "{:<w$}  {:<6}  {:>4}  {:>4}  {:>5}  {}",
                t.topic,
                t.pattern,
                count(t.senders),
                count(t.receivers),
                t.nodes,
                t.type_name
            )?;
        }
        if list.is_empty() {
            writeln!(out, "(no services in arm {})", ns.arm())?;
        }
    }
    Ok(list)
}

/// Type name of the publish-subscribe service `service`, `None` when it does not exist.
pub fn topic_type(ns: &Namespace, service: &str) -> Result<Option<String>, IntrospectError> {
    let config = domain_config(ns)?;
    let name = service_name(service)?;
    let d =
        ipc::Service::details(&name, &config, MessagingPattern::PublishSubscribe).map_err(|e| {
            IntrospectError::List {
                arm: ns.arm().to_string(),
                cause: Box::new(e),
            }
        })?;
    Ok(d.map(|d| {
        type_name_of(
            &d.static_details
                .publish_subscribe()
                .message_type_details()
                .payload,
        )
    }))
}

/// Waits (politely, ending on signals) until `service` exists; returns its type name.
fn await_topic(
    node: &Node,
    service: &str,
    limit: Option<Duration>,
) -> Result<Option<String>, IntrospectError> {
    let start = Instant::now();
    loop {
        if let Some(t) = topic_type(node.namespace(), service)? {
            return Ok(Some(t));
        }
        if limit.is_some_and(|l| start.elapsed() >= l) {
            return Err(IntrospectError::NoSuchTopic {
                topic: service.to_string(),
                arm: node.namespace().arm().to_string(),
            });
        }
        if !node.wait(Duration::from_millis(20)) {
            return Ok(None);
        }
    }
}

/// Options of [`echo`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EchoOptions {
    /// Topic, relative to the arm (`module/2/state`) or full (`pbt/<arm>/…`).
    pub topic: String,
    /// One JSON object per line instead of the indented text form.
    pub json: bool,
    /// Stop after this many samples. By default, this is `None` (until a signal).
    pub count: Option<u64>,
    /// Stop when nothing arrived for this long (also while waiting for the topic to appear).
    /// By default, this is `None` (wait forever).
    pub idle_timeout: Option<Duration>,
}

impl EchoOptions {
    /// Echo `topic` with the defaults.
    pub fn new(topic: &str) -> Self {
        Self {
            topic: topic.to_string(),
            json: false,
            count: None,
            idle_timeout: None,
        }
    }
}

struct EchoRun<'a> {
    node: &'a Node,
    service: &'a str,
    out: &'a mut dyn Write,
    opts: &'a EchoOptions,
}

impl Visitor for EchoRun<'_> {
    type Output = Result<u64, IntrospectError>;
    fn visit<T: Message>(self) -> Self::Output {
        let topic = Topic::<T>::custom(self.service).map_err(|_| IntrospectError::NoSuchTopic {
            topic: self.service.to_string(),
            arm: self.node.namespace().arm().to_string(),
        })?;
        let sub = self.node.stream_subscriber(&topic, true)?;
        let mut printed = 0u64;
        let mut last = Instant::now();
        loop {
            if self.opts.count.is_some_and(|c| printed >= c) {
                return Ok(printed);
            }
            while let Some(r) = sub.next()? {
                let v = r.to_json();
                if self.opts.json {
                    writeln!(self.out, "{v}")?;
                } else {
                    write_text(self.out, &v, 0)?;
                    writeln!(self.out, "---")?;
                }
                printed += 1;
                last = Instant::now();
                if self.opts.count.is_some_and(|c| printed >= c) {
                    self.out.flush()?;
                    return Ok(printed);
                }
            }
            self.out.flush()?;
            if self.opts.idle_timeout.is_some_and(|t| last.elapsed() >= t) {
                return Ok(printed);
            }
            sub.wait_for_sample(Duration::from_millis(100))?;
            if !self.node.wait(Duration::ZERO) {
                return Ok(printed);
            }
        }
    }
}

/// `pbt echo <topic> [--json]`: prints decoded samples; returns how many.
pub fn echo(
    ns: &Namespace,
    out: &mut dyn Write,
    opts: &EchoOptions,
) -> Result<u64, IntrospectError> {
    let node = introspection_node(ns, "echo")?;
    let service = ns.resolve(&opts.topic);
    let Some(type_name) = await_topic(&node, &service, opts.idle_timeout)? else {
        return Ok(0);
    };
    let run = EchoRun {
        node: &node,
        service: &service,
        out,
        opts,
    };
    dispatch(&type_name, run).unwrap_or(Err(IntrospectError::UnknownType {
        topic: service.clone(),
        type_name,
    }))
}

/// Writes a JSON value as indented `key: value` text (the `echo` text form, YAML-like).
pub fn write_text(out: &mut dyn Write, v: &Value, indent: usize) -> std::io::Result<()> {
    let mut lines = Vec::new();
    text_lines(v, indent, &mut lines);
    for l in lines {
        writeln!(out, "{l}")?;
    }
    Ok(())
}

fn text_lines(v: &Value, indent: usize, lines: &mut Vec<String>) {
    let pad = "  ".repeat(indent);
    match v {
        Value::Object(map) => {
            for (k, val) in map {
                let nested = match val {
                    Value::Object(m) => !m.is_empty(),
                    Value::Array(items) => items.iter().any(|i| i.is_object() || i.is_array()),
                    _ => false,
                };
                if nested {
                    lines.push(format!("{pad}{k}:"));
                    text_lines(val, indent + 1, lines);
                } else {
                    lines.push(format!("{pad}{k}: {}", scalar(val)));
                }
            }
        }
        Value::Array(items) => {
            for item in items {
                let mut sub = Vec::new();
                text_lines(item, indent + 1, &mut sub);
                let inner = "  ".repeat(indent + 1);
                for (i, l) in sub.into_iter().enumerate() {
                    let body = l.strip_prefix(&inner).unwrap_or(&l).to_string();
                    if i == 0 {
                        lines.push(format!("{pad}- {body}"));
                    } else {
                        lines.push(format!("{pad}  {body}"));
                    }
                }
            }
        }
        other => lines.push(format!("{pad}{}", scalar(other))),
    }
}

fn scalar(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        Value::Array(items) => {
            let parts: Vec<String> = items.iter().map(scalar).collect();
            format!("[{}]", parts.join(", "))
        }
        other => other.to_string(),
    }
}

/// Options of [`hz`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HzOptions {
    /// Topic, relative to the arm or full.
    pub topic: String,
    /// Measure for this long (after the first sample). By default, this is 5 s.
    pub duration: Duration,
    /// Also stop after this many samples. By default, this is `None`.
    pub count: Option<u64>,
    /// Print JSON instead of text.
    pub json: bool,
    /// Give up when no sample arrived for this long. By default, this is 10 s.
    pub idle_timeout: Duration,
}

impl HzOptions {
    /// Measure `topic` with the defaults.
    pub fn new(topic: &str) -> Self {
        Self {
            topic: topic.to_string(),
            duration: Duration::from_secs(5),
            count: None,
            json: false,
            idle_timeout: Duration::from_secs(10),
        }
    }
}

/// Rate and jitter of a topic, from the publishers' time stamps.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct HzReport {
    /// Samples received.
    pub samples: u64,
    /// Mean rate `[Hz]`.
    pub rate_hz: f64,
    /// Mean period `[s]`.
    pub period_mean_s: f64,
    /// Standard deviation of the period (jitter) `[s]`.
    pub period_std_s: f64,
    /// Shortest period `[s]`.
    pub period_min_s: f64,
    /// Longest period `[s]`.
    pub period_max_s: f64,
    /// Samples that never reached this reader (sequence gaps).
    pub missed: u64,
    /// Publishers seen.
    pub publishers: u64,
}

struct HzRun<'a> {
    node: &'a Node,
    service: &'a str,
    opts: &'a HzOptions,
}

impl Visitor for HzRun<'_> {
    type Output = Result<HzReport, IntrospectError>;
    fn visit<T: Message>(self) -> Self::Output {
        let topic = Topic::<T>::custom(self.service).map_err(|_| IntrospectError::NoSuchTopic {
            topic: self.service.to_string(),
            arm: self.node.namespace().arm().to_string(),
        })?;
        let sub = self.node.stream_subscriber(&topic, true)?;
        // Per publisher: previous stamp; periods are taken within one publisher.
        let mut prev: BTreeMap<String, u64> = BTreeMap::new();
        let mut periods: Vec<f64> = Vec::new();
        let mut samples = 0u64;
        let mut first: Option<Instant> = None;
        let mut last = Instant::now();
        loop {
            while let Some(r) = sub.next()? {
                samples += 1;
                last = Instant::now();
                first.get_or_insert(last);
                let stamp = r.header().stamp_ns;
                if let Some(p) = prev.insert(r.origin(), stamp) {
                    if matches!(r.status(), SeqStatus::InOrder) && stamp > p {
                        periods.push((stamp - p) as f64 * 1e-9);
                    }
                }
            }
            let done_time = first.is_some_and(|f| f.elapsed() >= self.opts.duration);
            let done_count = self.opts.count.is_some_and(|c| samples >= c);
            let idle = last.elapsed() >= self.opts.idle_timeout;
            if done_time || done_count || idle || !self.node.wait(Duration::ZERO) {
                break;
            }
            sub.wait_for_sample(Duration::from_millis(50))?;
        }
        let stats = sub.stats();
        let mut rep = HzReport {
            samples,
            missed: stats.missed,
            publishers: stats.publishers_seen,
            ..HzReport::default()
        };
        if !periods.is_empty() {
            let n = periods.len() as f64;
            let mean = periods.iter().sum::<f64>() / n;
            let var = periods.iter().map(|p| (p - mean).powi(2)).sum::<f64>() / n;
            rep.period_mean_s = mean;
            rep.period_std_s = var.sqrt();
            rep.period_min_s = periods.iter().copied().fold(f64::INFINITY, f64::min);
            rep.period_max_s = periods.iter().copied().fold(0.0, f64::max);
            rep.rate_hz = if mean > 0.0 { 1.0 / mean } else { 0.0 };
        }
        Ok(rep)
    }
}

/// `pbt hz <topic>`: measures rate and jitter and prints one report.
pub fn hz(
    ns: &Namespace,
    out: &mut dyn Write,
    opts: &HzOptions,
) -> Result<HzReport, IntrospectError> {
    let node = introspection_node(ns, "hz")?;
    let service = ns.resolve(&opts.topic);
    let Some(type_name) = await_topic(&node, &service, Some(opts.idle_timeout))? else {
        return Ok(HzReport::default());
    };
    let run = HzRun {
        node: &node,
        service: &service,
        opts,
    };
    let rep = dispatch(&type_name, run).unwrap_or(Err(IntrospectError::UnknownType {
        topic: service.clone(),
        type_name,
    }))?;
    if opts.json {
        writeln!(
            out,
            "{}",
            json!({
                "topic": service, "samples": rep.samples, "rate_hz": rep.rate_hz,
                "period_mean_s": rep.period_mean_s, "period_std_s": rep.period_std_s,
                "period_min_s": rep.period_min_s, "period_max_s": rep.period_max_s,
                "missed": rep.missed, "publishers": rep.publishers,
            })
        )?;
    } else {
        writeln!(
            out,
            "{service}: {:.2} Hz over {} samples; period mean {:.3} ms, std {:.1} µs, min {:.3} ms, max {:.3} ms; missed {}, publishers {}",
            rep.rate_hz,
            rep.samples,
            rep.period_mean_s * 1e3,
            rep.period_std_s * 1e6,
            rep.period_min_s * 1e3,
            rep.period_max_s * 1e3,
            rep.missed,
            rep.publishers
        )?;
    }
    Ok(rep)
}

/// Options of [`nodes`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct NodesOptions {
    /// Remove the stale resources of dead nodes (they are then listed as `cleaned`).
    pub cleanup: bool,
    /// Print JSON (an array) instead of a table.
    pub json: bool,
}

/// `pbt nodes`: lists the arm's nodes as alive, dead or cleaned.
pub fn nodes(
    ns: &Namespace,
    out: &mut dyn Write,
    opts: &NodesOptions,
) -> Result<Vec<NodeInfo>, IntrospectError> {
    let (list, report) = scan(ns, opts.cleanup)?;
    let why = |n: &NodeInfo| {
        report
            .failed
            .iter()
            .find(|(f, _)| f.id == n.id)
            .map(|(_, e)| e.clone())
    };
    if opts.json {
        let v: Vec<Value> = list
            .iter()
            .map(|n| {
                let mut o =
                    json!({"name": n.name, "pid": n.pid, "state": n.life.name(), "id": n.id});
                if let Some(e) = why(n) {
                    o["cleanup_error"] = Value::String(e);
                }
                o
            })
            .collect();
        writeln!(out, "{}", Value::Array(v))?;
    } else {
        writeln!(out, "{:<12}  {:>8}  {:<40}  ID", "STATE", "PID", "NAME")?;
        for n in &list {
            let note = why(n)
                .map(|e| format!("  (cannot clean: {e})"))
                .unwrap_or_default();
            let (state, pid, name, id) = (n.life.name(), n.pid, &n.name, &n.id);
            writeln!(out, "{state:<12}  {pid:>8}  {name:<40}  {id}{note}")?;
        }
        let dead = list.iter().filter(|n| n.life == NodeLife::Dead).count();
        if dead > 0 {
            writeln!(
                out,
                "({dead} dead; `nodes --cleanup` removes their resources)"
            )?;
        }
    }
    Ok(list)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_form_is_yaml_like() {
        let v = json!({"a": 1, "b": {"c": "x"}, "m": [{"p": 1.5, "q": 2}], "v": [1, 2]});
        let mut out = Vec::new();
        write_text(&mut out, &v, 0).unwrap();
        let text = String::from_utf8(out).unwrap();
        assert_eq!(
            text,
            "a: 1\nb:\n  c: x\nm:\n  - p: 1.5\n    q: 2\nv: [1, 2]\n"
        );
    }
}
