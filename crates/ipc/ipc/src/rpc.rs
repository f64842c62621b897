//! Typed request-response (the planner): a [`Client`] sends, a [`Server`] answers; both can
//! sleep on the service's wake-up event instead of polling.

use std::cell::Cell;
use std::fmt;
use std::ops::Deref;
use std::sync::Arc;
use std::time::{Duration, Instant};

use iceoryx2::active_request::ActiveRequest;
use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::client::Client as IoxClient;
use iceoryx2::port::event_id::EventId;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::server::Server as IoxServer;
use iceoryx2::prelude::{ipc, PortFactory as _};
use iceoryx2::response::Response;
use pbt_msgs::qos::wake_id;
use pbt_msgs::{monotonic_ns, Message, RpcTopic};

use crate::error::{OpenError, ReceiveError, SendError};
use crate::node::{DomainRelease, Node};
use crate::pubsub::{listener_error, port_error};
use crate::services::{self, RpcFactory};

fn wait_on(
    listener: &Listener<ipc::Service>,
    name: &str,
    timeout: Duration,
    mut ready: impl FnMut() -> bool,
) -> Result<bool, ReceiveError> {
    let deadline = Instant::now() + timeout;
    loop {
        if ready() {
            return Ok(true);
        }
        let now = Instant::now();
        if now >= deadline {
            return Ok(false);
        }
        match listener.timed_wait(|_| {}, deadline - now) {
            Ok(_) => {}
            Err(ListenerWaitError::InterruptSignal) => return Ok(false),
            Err(e) => {
                return Err(ReceiveError::Wait {
                    service: name.to_string(),
                    cause: Box::new(e),
                })
            }
        }
    }
}

/// Sends requests of type `Req` and receives replies of type `Resp`.
pub struct Client<Req: Message, Resp: Message> {
    name: String,
    factory: RpcFactory<Req, Resp>,
    port: IoxClient<ipc::Service, Req, (), Resp, ()>,
    notifier: Notifier<ipc::Service>,
    listener: Listener<ipc::Service>,
    sequence: Cell<u64>,
    _release: Arc<DomainRelease>,
}

impl<Req: Message, Resp: Message> fmt::Debug for Client<Req, Resp> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Client")
            .field("service", &self.name)
            .field("sequence", &self.sequence.get())
            .finish_non_exhaustive()
    }
}

impl<Req: Message, Resp: Message> Client<Req, Resp> {
    pub(crate) fn open(node: &Node, topic: &RpcTopic<Req, Resp>) -> Result<Self, OpenError> {
        let name = topic.name().to_string();
        let q = topic.qos();
        let factory = services::rpc::<Req, Resp>(node, &name, &q)?;
        let port = factory
            .client_builder()
            .create()
            .map_err(|e| port_error(&name, "client", q.max_clients, e))?;
        let events = services::rpc_wake_event(node, &name, &q)?;
        let notifier = events
            .notifier_builder()
            .default_event_id(EventId::new(wake_id::REQUEST))
            .create()
            .map_err(|e| port_error(&name, "notifier", q.max_clients, e))?;
        let listener = events
            .listener_builder()
            .create()
            .map_err(|e| listener_error(node, &name, q.max_clients, e))?;
        Ok(Self {
            name,
            factory,
            port,
            notifier,
            listener,
            sequence: Cell::new(0),
            _release: node.release.clone(),
        })
    }

    /// The service name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Servers currently registered at the service.
    pub fn servers(&self) -> usize {
        self.factory.dynamic_config().number_of_servers()
    }

    /// Sends `request` (stamped with the next sequence number and the time) and wakes the
    /// servers.
    pub fn request(&self, request: &Req) -> Result<PendingReply<'_, Req, Resp>, SendError> {
        let loan = self.port.loan_uninit().map_err(|e| SendError::Loan {
            service: self.name.clone(),
            cause: Box::new(e),
        })?;
        let mut loan = loan.write_payload(*request);
        let seq = self.sequence.get() + 1;
        self.sequence.set(seq);
        let header = loan.payload_mut().header_mut();
        header.sequence = seq;
        header.stamp_ns = monotonic_ns();
        let pending = loan.send().map_err(|e| SendError::Send {
            service: self.name.clone(),
            cause: Box::new(e),
        })?;
        let _ = self.notifier.notify();
        Ok(PendingReply {
            client: self,
            pending,
        })
    }
}

impl<Req: Message, Resp: Message> Client<Req, Resp> {
    /// Sends `request` as [`Client::request`] does, and returns a handle that does not borrow
    /// the client: a caller that must not block (a loop with other work, a lockstep turn)
    /// keeps it and looks for the reply with [`Detached::try_receive`] later.
    pub fn request_detached(&self, request: &Req) -> Result<Detached<Req, Resp>, SendError> {
        let PendingReply { pending, .. } = self.request(request)?;
        Ok(Detached {
            name: self.name.clone(),
            pending,
        })
    }
}

/// The next reply to `pending` of service `name`, if one arrived.
fn receive<Req: Message, Resp: Message>(
    pending: &PendingResponse<ipc::Service, Req, (), Resp, ()>,
    name: &str,
) -> Result<Option<Reply<Resp>>, ReceiveError> {
    let r = pending.receive().map_err(|e| ReceiveError::Receive {
        service: name.to_string(),
        cause: Box::new(e),
    })?;
    Ok(r.map(|response| Reply { response }))
}

/// A sent request whose replies are looked for without the client ([`Client::request_detached`]).
pub struct Detached<Req: Message, Resp: Message> {
    name: String,
    pending: PendingResponse<ipc::Service, Req, (), Resp, ()>,
}

impl<Req: Message, Resp: Message> fmt::Debug for Detached<Req, Resp> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Detached")
            .field("service", &self.name)
            .finish_non_exhaustive()
    }
}

impl<Req: Message, Resp: Message> Detached<Req, Resp> {
    /// The next reply if one arrived.
    pub fn try_receive(&self) -> Result<Option<Reply<Resp>>, ReceiveError> {
        receive(&self.pending, &self.name)
    }

    /// False once every server that got the request dropped it without (further) replies.
    pub fn is_connected(&self) -> bool {
        self.pending.is_connected()
    }
}

/// A reply, still in shared memory; dereferences to the message.
pub struct Reply<Resp: Message> {
    response: Response<ipc::Service, Resp, ()>,
}

impl<Resp: Message> Deref for Reply<Resp> {
    type Target = Resp;

    fn deref(&self) -> &Resp {
        self.response.payload()
    }
}

impl<Resp: Message> fmt::Debug for Reply<Resp> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Debug::fmt(self.response.payload(), f)
    }
}

/// A sent request waiting for its replies (a server may stream several).
pub struct PendingReply<'c, Req: Message, Resp: Message> {
    client: &'c Client<Req, Resp>,
    pending: PendingResponse<ipc::Service, Req, (), Resp, ()>,
}

impl<Req: Message, Resp: Message> PendingReply<'_, Req, Resp> {
    /// The next reply if one arrived.
    pub fn try_receive(&self) -> Result<Option<Reply<Resp>>, ReceiveError> {
        receive(&self.pending, &self.client.name)
    }

    /// Waits up to `timeout` for the next reply (sleeping on the wake-up event).
    pub fn wait(&self, timeout: Duration) -> Result<Option<Reply<Resp>>, ReceiveError> {
        let ready = wait_on(&self.client.listener, &self.client.name, timeout, || {
            self.pending.has_response()
        })?;
        if ready {
            self.try_receive()
        } else {
            Ok(None)
        }
    }

    /// False once every server that got the request dropped it without (further) replies.
    pub fn is_connected(&self) -> bool {
        self.pending.is_connected()
    }
}

/// Answers requests of type `Req` with replies of type `Resp`.
pub struct Server<Req: Message, Resp: Message> {
    name: String,
    port: IoxServer<ipc::Service, Req, (), Resp, ()>,
    notifier: Notifier<ipc::Service>,
    listener: Listener<ipc::Service>,
    sequence: Cell<u64>,
    _release: Arc<DomainRelease>,
}

impl<Req: Message, Resp: Message> fmt::Debug for Server<Req, Resp> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Server")
            .field("service", &self.name)
            .finish_non_exhaustive()
    }
}

impl<Req: Message, Resp: Message> Server<Req, Resp> {
    pub(crate) fn open(node: &Node, topic: &RpcTopic<Req, Resp>) -> Result<Self, OpenError> {
        let name = topic.name().to_string();
        let q = topic.qos();
        let factory = services::rpc::<Req, Resp>(node, &name, &q)?;
        let port = factory
            .server_builder()
            .create()
            .map_err(|e| port_error(&name, "server", q.max_servers, e))?;
        let events = services::rpc_wake_event(node, &name, &q)?;
        let notifier = events
            .notifier_builder()
            .default_event_id(EventId::new(wake_id::RESPONSE))
            .create()
            .map_err(|e| port_error(&name, "notifier", q.max_servers, e))?;
        let listener = events
            .listener_builder()
            .create()
            .map_err(|e| listener_error(node, &name, q.max_servers, e))?;
        Ok(Self {
            name,
            port,
            notifier,
            listener,
            sequence: Cell::new(0),
            _release: node.release.clone(),
        })
    }

    /// The service name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The wake-up listener, to attach to a WaitSet.
    pub fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }

    /// The next request if one is waiting.
    pub fn try_next(&self) -> Result<Option<IncomingRequest<'_, Req, Resp>>, ReceiveError> {
        let _ = self.listener.try_wait(|_| {});
        let r = self.port.receive().map_err(|e| ReceiveError::Receive {
            service: self.name.clone(),
            cause: Box::new(e),
        })?;
        Ok(r.map(|active| IncomingRequest {
            server: self,
            active,
        }))
    }

    /// Waits up to `timeout` until a request is waiting (sleeping on the wake-up event).
    pub fn wait_for_request(&self, timeout: Duration) -> Result<bool, ReceiveError> {
        wait_on(&self.listener, &self.name, timeout, || {
            self.port.has_requests().unwrap_or(false)
        })
    }
}

/// A request being served; dereferences to the request message.
pub struct IncomingRequest<'s, Req: Message, Resp: Message> {
    server: &'s Server<Req, Resp>,
    active: ActiveRequest<ipc::Service, Req, (), Resp, ()>,
}

impl<Req: Message, Resp: Message> IncomingRequest<'_, Req, Resp> {
    /// The request.
    pub fn request(&self) -> &Req {
        self.active.payload()
    }

    /// Sends one reply (stamped like a sample) and wakes the client; may be called more than
    /// once to stream several replies.
    pub fn reply(&self, reply: &Resp) -> Result<(), SendError> {
        let name = &self.server.name;
        let loan = self.active.loan_uninit().map_err(|e| SendError::Loan {
            service: name.clone(),
            cause: Box::new(e),
        })?;
        let mut loan = loan.write_payload(*reply);
        let seq = self.server.sequence.get() + 1;
        self.server.sequence.set(seq);
        let header = loan.payload_mut().header_mut();
        header.sequence = seq;
        header.stamp_ns = monotonic_ns();
        loan.send().map_err(|e| SendError::Send {
            service: name.clone(),
            cause: Box::new(e),
        })?;
        let _ = self.server.notifier.notify();
        Ok(())
    }
}

impl<Req: Message, Resp: Message> Deref for IncomingRequest<'_, Req, Resp> {
    type Target = Req;

    fn deref(&self) -> &Req {
        self.active.payload()
    }
}

impl Node {
    /// A request-response client on `topic`.
    pub fn client<Req: Message, Resp: Message>(
        &self,
        topic: &RpcTopic<Req, Resp>,
    ) -> Result<Client<Req, Resp>, OpenError> {
        Client::open(self, topic)
    }

    /// A request-response server on `topic`.
    pub fn server<Req: Message, Resp: Message>(
        &self,
        topic: &RpcTopic<Req, Resp>,
    ) -> Result<Server<Req, Resp>, OpenError> {
        Server::open(self, topic)
    }
}
