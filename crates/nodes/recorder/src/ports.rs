//! Ports of any message type chosen at run time by its name, moving the samples' bytes:
//! what the recorder, the replay and the re-run have in common.

use pbt_ipc::{Node, Publisher, SeqStatus, Subscriber};
use pbt_msgs::{from_plain_bytes, plain_bytes, visit_type, Message, Topic, TypeVisitor};

/// What a [`BytesIn`] calls for each sample: its bytes and how it followed the one before.
pub(crate) type Each<'a> = dyn FnMut(&[u8], SeqStatus) -> Result<(), String> + 'a;

/// A subscriber handing out each sample's bytes with its sequence status.
pub(crate) trait BytesIn {
    /// Calls `each` for every sample that arrived, in order; stops at its first error.
    fn drain(&mut self, each: &mut Each<'_>) -> Result<(), String>;
}

/// A publisher sending recorded bytes with their header as it is.
pub(crate) trait BytesOut {
    fn send(&self, bytes: &[u8]) -> Result<(), String>;
}

struct In<T: Message>(Subscriber<T>);

impl<T: Message> BytesIn for In<T> {
    fn drain(&mut self, each: &mut Each<'_>) -> Result<(), String> {
        while let Some(r) = self.0.next().map_err(|e| e.to_string())? {
            let bytes = plain_bytes(r.value())
                .ok_or_else(|| format!("{} has no plain byte layout", T::TYPE_NAME))?;
            each(bytes, r.status())?;
        }
        Ok(())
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
}

struct OpenIn<'a>(&'a Node, &'a str);

impl TypeVisitor for OpenIn<'_> {
    type Output = Result<Box<dyn BytesIn>, String>;
    fn visit<T: Message>(self) -> Self::Output {
        let topic = Topic::<T>::custom(self.1).map_err(|e| e.to_string())?;
        Ok(Box::new(In(self
            .0
            .subscriber(&topic)
            .map_err(|e| e.to_string())?)))
    }
}

struct OpenOut<'a>(&'a Node, &'a str);

impl TypeVisitor for OpenOut<'_> {
    type Output = Result<Box<dyn BytesOut>, String>;
    fn visit<T: Message>(self) -> Self::Output {
        let topic = Topic::<T>::custom(self.1).map_err(|e| e.to_string())?;
        Ok(Box::new(Out(self
            .0
            .publisher(&topic)
            .map_err(|e| e.to_string())?)))
    }
}

fn unknown(type_name: &str) -> String {
    format!("{type_name} is unknown to this build")
}

/// A subscriber of `service` carrying the message type named `type_name`.
pub(crate) fn subscribe(
    node: &Node,
    service: &str,
    type_name: &str,
) -> Result<Box<dyn BytesIn>, String> {
    visit_type(type_name, OpenIn(node, service)).unwrap_or_else(|| Err(unknown(type_name)))
}

/// A publisher of `service` carrying the message type named `type_name`.
pub(crate) fn publish(
    node: &Node,
    service: &str,
    type_name: &str,
) -> Result<Box<dyn BytesOut>, String> {
    visit_type(type_name, OpenOut(node, service)).unwrap_or_else(|| Err(unknown(type_name)))
}
