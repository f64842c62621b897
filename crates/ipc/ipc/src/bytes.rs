//! Ports of any message type chosen at run time by its name, moving the samples' bytes with
//! their headers: what the recorder, the replay, the re-run and the bridge's relays share.

use crate::{Node, Publisher, SeqStatus, Subscriber};
use pbt_msgs::{from_plain_bytes, plain_bytes, visit_type, Message, Topic, TypeVisitor};

/// What a [`BytesIn`] calls for each sample: its bytes and how it followed the one before.
pub type Each<'a> = dyn FnMut(&[u8], SeqStatus) -> Result<(), String> + 'a;

/// A subscriber handing out each sample's bytes with its sequence status.
pub trait BytesIn {
    /// Calls `each` for every sample that arrived, in order; stops at its first error.
    fn drain(&mut self, each: &mut Each<'_>) -> Result<(), String> {
        self.drain_up_to(usize::MAX, each).map(|_| ())
    }

    /// [`BytesIn::drain`] for at most `max` samples; returns how many it took.
    fn drain_up_to(&mut self, max: usize, each: &mut Each<'_>) -> Result<usize, String>;
}

/// A publisher sending recorded bytes with their header as it is.
pub trait BytesOut {
    /// Publishes `bytes` (one message of the port's type) verbatim: sequence and stamp kept.
    fn send(&self, bytes: &[u8]) -> Result<(), String>;
    /// Publishes `bytes` with the port's own next sequence number and the stamp they carry:
    /// samples of several publishers merged into one stream (a bridge's heartbeats) stay a
    /// sequence without gaps.
    fn send_renumbered(&self, bytes: &[u8]) -> Result<(), String>;
}

struct In<T: Message>(Subscriber<T>);

impl<T: Message> BytesIn for In<T> {
    fn drain_up_to(&mut self, max: usize, each: &mut Each<'_>) -> Result<usize, String> {
        let mut n = 0;
        while n < max {
            let Some(r) = self.0.next().map_err(|e| e.to_string())? else {
                break;
            };
            let bytes = plain_bytes(r.value())
                .ok_or_else(|| format!("{} has no plain byte layout", T::TYPE_NAME))?;
            each(bytes, r.status())?;
            n += 1;
        }
        Ok(n)
    }
}

struct Out<T: Message>(Publisher<T>);

impl<T: Message> BytesOut for Out<T> {
    fn send(&self, bytes: &[u8]) -> Result<(), String> {
        let value: T = from_plain_bytes(bytes)
            .ok_or_else(|| format!("{} bytes are not a {}", bytes.len(), T::TYPE_NAME))?;
        self.0.publish_verbatim(&value).map_err(|e| e.to_string())?;
        Ok(())
    }

    fn send_renumbered(&self, bytes: &[u8]) -> Result<(), String> {
        let value: T = from_plain_bytes(bytes)
            .ok_or_else(|| format!("{} bytes are not a {}", bytes.len(), T::TYPE_NAME))?;
        let stamp = value.header().stamp_ns;
        self.0
            .publish_stamped(&value, stamp)
            .map_err(|e| e.to_string())?;
        Ok(())
    }
}

/// `.2`: a service a tunnel may have created ([`Node::tunnel_subscriber`]).
struct OpenIn<'a>(&'a Node, &'a str, bool);

impl TypeVisitor for OpenIn<'_> {
    type Output = Result<Box<dyn BytesIn>, String>;
    fn visit<T: Message>(self) -> Self::Output {
        let topic = Topic::<T>::custom(self.1).map_err(|e| e.to_string())?;
        let port = if self.2 {
            self.0.tunnel_subscriber(&topic)
        } else {
            self.0.stream_subscriber(&topic, false)
        };
        Ok(Box::new(In(port.map_err(|e| e.to_string())?)))
    }
}

/// `.2`: a service a tunnel may have created ([`Node::tunnel_publisher`]).
struct OpenOut<'a>(&'a Node, &'a str, bool);

impl TypeVisitor for OpenOut<'_> {
    type Output = Result<Box<dyn BytesOut>, String>;
    fn visit<T: Message>(self) -> Self::Output {
        let topic = Topic::<T>::custom(self.1).map_err(|e| e.to_string())?;
        let port = if self.2 {
            self.0.tunnel_publisher(&topic)
        } else {
            self.0.publisher(&topic)
        };
        Ok(Box::new(Out(port.map_err(|e| e.to_string())?)))
    }
}

fn unknown(type_name: &str) -> String {
    format!("{type_name} is unknown to this build")
}

/// A subscriber of `service` carrying the message type named `type_name`; its readers want
/// every sample (a recorder, a relay), so it has the topic's deepest buffer
/// ([`Node::stream_subscriber`]).
pub fn subscribe(node: &Node, service: &str, type_name: &str) -> Result<Box<dyn BytesIn>, String> {
    visit_type(type_name, OpenIn(node, service, false)).unwrap_or_else(|| Err(unknown(type_name)))
}

/// [`subscribe`] on a service a tunnel may have created with settings of its own.
pub fn subscribe_tunnel(
    node: &Node,
    service: &str,
    type_name: &str,
) -> Result<Box<dyn BytesIn>, String> {
    visit_type(type_name, OpenIn(node, service, true)).unwrap_or_else(|| Err(unknown(type_name)))
}

/// A publisher of `service` carrying the message type named `type_name`.
pub fn publish(node: &Node, service: &str, type_name: &str) -> Result<Box<dyn BytesOut>, String> {
    visit_type(type_name, OpenOut(node, service, false)).unwrap_or_else(|| Err(unknown(type_name)))
}

/// [`publish`] on a service a tunnel may have created with settings of its own.
pub fn publish_tunnel(
    node: &Node,
    service: &str,
    type_name: &str,
) -> Result<Box<dyn BytesOut>, String> {
    visit_type(type_name, OpenOut(node, service, true)).unwrap_or_else(|| Err(unknown(type_name)))
}
