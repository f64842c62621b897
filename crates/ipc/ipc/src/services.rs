//! The one place that builds services: every pbt service is opened or created here, with the
//! QoS fixed in `pbt_msgs::qos`, so whichever process comes first creates exactly what every
//! other one expects.

use std::time::{Duration, Instant};

use iceoryx2::port::event_id::EventId;
use iceoryx2::prelude::{ipc, MessagingPattern, ServiceName};
use iceoryx2::service::builder::event::{EventCreateError, EventOpenError, EventOpenOrCreateError};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeCreateError, PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::builder::request_response::{
    RequestResponseCreateError, RequestResponseOpenError, RequestResponseOpenOrCreateError,
};
use iceoryx2::service::port_factory::{event, publish_subscribe, request_response};
use iceoryx2::service::static_config::message_type_details::TypeDetail;
use iceoryx2::service::Service as _;
use pbt_msgs::qos::{wake_id, Delivery, RpcQos};
use pbt_msgs::{split_type_name, Message, Qos};

use crate::error::OpenError;
use crate::node::Node;

/// How long an open is retried while another process is creating or removing the service.
const IN_FLUX_RETRY: Duration = Duration::from_secs(2);

pub(crate) type PubSubFactory<T> = publish_subscribe::PortFactory<ipc::Service, T, ()>;
pub(crate) type EventFactory = event::PortFactory<ipc::Service>;
pub(crate) type RpcFactory<Req, Resp> =
    request_response::PortFactory<ipc::Service, Req, (), Resp, ()>;

pub(crate) fn service_name(name: &str) -> Result<ServiceName, OpenError> {
    ServiceName::new(name).map_err(|_| OpenError::BadName {
        service: name.to_string(),
    })
}

/// Retries `f` while iceoryx2 reports a transient state (another process is creating or
/// removing the service); gives up after [`IN_FLUX_RETRY`].
fn retry<R, E: Copy>(
    mut f: impl FnMut() -> Result<R, E>,
    transient: impl Fn(E) -> bool,
) -> Result<R, E> {
    let start = Instant::now();
    loop {
        match f() {
            Err(e) if transient(e) && start.elapsed() < IN_FLUX_RETRY => {
                std::thread::sleep(Duration::from_millis(5));
            }
            other => return other,
        }
    }
}

/// Opens the publish-subscribe service `name` for `T` with whatever settings it has (only the
/// type must match), or creates it with `T::QOS` when there is none: the services a tunnel
/// mirrors from another machine carry the tunnel's settings, not ours.
pub(crate) fn pubsub_any<T: Message>(
    node: &Node,
    name: &str,
) -> Result<(PubSubFactory<T>, bool), OpenError> {
    let sname = service_name(name)?;
    match node
        .inner
        .service_builder(&sname)
        .publish_subscribe::<T>()
        .open()
    {
        Ok(f) => Ok((f, false)),
        Err(PublishSubscribeOpenError::DoesNotExist) => {
            Ok((pubsub_with::<T>(node, name, tunnel_qos(T::QOS))?, true))
        }
        Err(PublishSubscribeOpenError::IncompatibleTypes) => Err(type_mismatch::<T>(
            node,
            name,
            &sname,
            MessagingPattern::PublishSubscribe,
        )),
        Err(e) => Err(OpenError::Service {
            service: name.to_string(),
            cause: Box::new(e),
        }),
    }
}

/// The settings of a tunnel's service that we create: `q` without the deep buffer for readers
/// of every sample. The tunnel's own stages (its carrier's inbox, the mirrors) hold 64 samples
/// whatever the service allows, and every port the tunnel opens on a deeper service costs it:
/// a debug bridge's discovery with two module-state services of 256 took 455–869 ms, close to
/// the launcher's 1 s for a hang (which it then was, in some runs); with 32, 427–478 ms.
pub(crate) const fn tunnel_qos(q: Qos) -> Qos {
    Qos {
        subscriber_max_buffer: q.subscriber_buffer,
        ..q
    }
}

/// Opens or creates the publish-subscribe service `name` for `T` with `T::QOS`.
pub(crate) fn pubsub<T: Message>(node: &Node, name: &str) -> Result<PubSubFactory<T>, OpenError> {
    pubsub_with::<T>(node, name, T::QOS)
}

/// [`pubsub`] with the settings `q`.
fn pubsub_with<T: Message>(node: &Node, name: &str, q: Qos) -> Result<PubSubFactory<T>, OpenError> {
    crate::sweep::settle_unsized_segments(&node.config);
    let sname = service_name(name)?;
    let attempt = || {
        retry(
            || {
                node.inner
                    .service_builder(&sname)
                    .publish_subscribe::<T>()
                    .enable_safe_overflow(q.delivery == Delivery::LatestValue)
                    .history_size(q.history)
                    .subscriber_max_buffer_size(q.subscriber_max_buffer)
                    .subscriber_max_borrowed_samples(q.subscriber_borrowed)
                    .max_publishers(q.max_publishers)
                    .max_subscribers(q.max_subscribers)
                    .max_nodes(q.max_nodes)
                    .open_or_create()
            },
            |e| {
                use PublishSubscribeCreateError as C;
                use PublishSubscribeOpenError as O;
                use PublishSubscribeOpenOrCreateError as E;
                matches!(
                    e,
                    E::SystemInFlux
                        | E::PublishSubscribeOpenError(O::IsMarkedForDestruction)
                        | E::PublishSubscribeCreateError(
                            C::AlreadyExists | C::IsBeingCreatedByAnotherInstance
                        )
                )
            },
        )
    };
    let mut result = attempt();
    if result.as_ref().is_err_and(|e| {
        matches!(
            e,
            PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                PublishSubscribeOpenError::HangsInCreation
            ) | PublishSubscribeOpenOrCreateError::PublishSubscribeCreateError(
                PublishSubscribeCreateError::HangsInCreation
            )
        )
    }) && remove_hung_service(node, &sname, MessagingPattern::PublishSubscribe)
    {
        result = attempt();
    }
    result.map_err(|e| {
        use PublishSubscribeOpenError as O;
        use PublishSubscribeOpenOrCreateError as E;
        match e {
            E::PublishSubscribeOpenError(O::IncompatibleTypes) => {
                type_mismatch::<T>(node, name, &sname, MessagingPattern::PublishSubscribe)
            }
            E::PublishSubscribeOpenError(O::Interrupt) => OpenError::Interrupted {
                service: name.to_string(),
            },
            E::PublishSubscribeOpenError(
                O::DoesNotSupportRequestedMinBufferSize
                | O::DoesNotSupportRequestedMinHistorySize
                | O::DoesNotSupportRequestedMinSubscriberBorrowedSamples
                | O::DoesNotSupportRequestedAmountOfPublishers
                | O::DoesNotSupportRequestedAmountOfSubscribers
                | O::DoesNotSupportRequestedAmountOfNodes
                | O::IncompatibleOverflowBehavior
                | O::IncompatibleMessagingPattern
                | O::IncompatibleAttributes
                | O::VersionMismatch,
            ) => OpenError::IncompatibleQos {
                service: name.to_string(),
                cause: Box::new(e),
            },
            E::PublishSubscribeOpenError(O::ExceedsMaxNumberOfNodes) => OpenError::Full {
                service: name.to_string(),
                port: "node",
                max: q.max_nodes,
            },
            other => OpenError::Service {
                service: name.to_string(),
                cause: Box::new(other),
            },
        }
    })
}

/// Opens or creates the wake-up event service that accompanies the service `name`.
pub(crate) fn wake_event(
    node: &Node,
    name: &str,
    max_notifiers: usize,
    max_listeners: usize,
    max_nodes: usize,
) -> Result<EventFactory, OpenError> {
    crate::sweep::settle_unsized_segments(&node.config);
    let sname = service_name(name)?;
    let attempt = || {
        retry(
            || {
                node.inner
                    .service_builder(&sname)
                    .event()
                    .max_notifiers(max_notifiers)
                    .max_listeners(max_listeners)
                    .max_nodes(max_nodes)
                    .event_id_max_value(wake_id::MAX)
                    .notifier_dead_event(EventId::new(wake_id::PEER_DIED))
                    .open_or_create()
            },
            |e| {
                use EventCreateError as C;
                use EventOpenError as O;
                use EventOpenOrCreateError as E;
                matches!(
                    e,
                    E::SystemInFlux
                        | E::EventOpenError(O::IsMarkedForDestruction)
                        | E::EventCreateError(
                            C::AlreadyExists | C::IsBeingCreatedByAnotherInstance
                        )
                )
            },
        )
    };
    let mut result = attempt();
    if result.as_ref().is_err_and(|e| {
        matches!(
            e,
            EventOpenOrCreateError::EventOpenError(EventOpenError::HangsInCreation)
        )
    }) && remove_hung_service(node, &sname, MessagingPattern::Event)
    {
        result = attempt();
    }
    result.map_err(|e| {
        use EventOpenError as O;
        use EventOpenOrCreateError as E;
        match e {
            E::EventOpenError(O::Interrupt) => OpenError::Interrupted {
                service: name.to_string(),
            },
            E::EventOpenError(O::ExceedsMaxNumberOfNodes) => OpenError::Full {
                service: name.to_string(),
                port: "node",
                max: max_nodes,
            },
            E::EventOpenError(
                O::DoesNotSupportRequestedAmountOfNotifiers
                | O::DoesNotSupportRequestedAmountOfListeners
                | O::DoesNotSupportRequestedMaxEventId
                | O::DoesNotSupportRequestedAmountOfNodes
                | O::IncompatibleNotifierDeadEvent
                | O::IncompatibleNotifierCreatedEvent
                | O::IncompatibleNotifierDroppedEvent
                | O::IncompatibleDeadline
                | O::IncompatibleMessagingPattern
                | O::IncompatibleAttributes,
            ) => OpenError::IncompatibleQos {
                service: name.to_string(),
                cause: Box::new(e),
            },
            other => OpenError::Service {
                service: name.to_string(),
                cause: Box::new(other),
            },
        }
    })
}

/// The wake-up event service of a topic with QoS `q`.
pub(crate) fn topic_wake_event(
    node: &Node,
    name: &str,
    q: &Qos,
) -> Result<EventFactory, OpenError> {
    wake_event(node, name, q.max_publishers, q.max_subscribers, q.max_nodes)
}

/// The wake-up event service of a request-response service with QoS `q`.
pub(crate) fn rpc_wake_event(
    node: &Node,
    name: &str,
    q: &RpcQos,
) -> Result<EventFactory, OpenError> {
    let ports = q.max_clients + q.max_servers;
    wake_event(node, name, ports, ports, q.max_nodes)
}

/// Opens or creates the request-response service `name` with QoS `q`.
pub(crate) fn rpc<Req: Message, Resp: Message>(
    node: &Node,
    name: &str,
    q: &RpcQos,
) -> Result<RpcFactory<Req, Resp>, OpenError> {
    crate::sweep::settle_unsized_segments(&node.config);
    let sname = service_name(name)?;
    let attempt = || {
        retry(
            || {
                node.inner
                    .service_builder(&sname)
                    .request_response::<Req, Resp>()
                    .enable_safe_overflow_for_requests(false)
                    .enable_safe_overflow_for_responses(false)
                    .max_clients(q.max_clients)
                    .max_servers(q.max_servers)
                    .max_active_requests_per_client(q.max_active_requests_per_client)
                    .max_response_buffer_size(q.max_response_buffer)
                    .max_borrowed_responses_per_pending_response(q.max_response_buffer)
                    .max_loaned_requests(2)
                    .max_nodes(q.max_nodes)
                    .open_or_create()
            },
            |e| {
                use RequestResponseCreateError as C;
                use RequestResponseOpenError as O;
                use RequestResponseOpenOrCreateError as E;
                matches!(
                    e,
                    E::SystemInFlux
                        | E::RequestResponseOpenError(O::IsMarkedForDestruction)
                        | E::RequestResponseCreateError(
                            C::AlreadyExists | C::IsBeingCreatedByAnotherInstance
                        )
                )
            },
        )
    };
    let mut result = attempt();
    if result.as_ref().is_err_and(|e| {
        matches!(
            e,
            RequestResponseOpenOrCreateError::RequestResponseOpenError(
                RequestResponseOpenError::HangsInCreation
            ) | RequestResponseOpenOrCreateError::RequestResponseCreateError(
                RequestResponseCreateError::HangsInCreation
            )
        )
    }) && remove_hung_service(node, &sname, MessagingPattern::RequestResponse)
    {
        result = attempt();
    }
    result.map_err(|e| {
        use RequestResponseOpenError as O;
        use RequestResponseOpenOrCreateError as E;
        match e {
            E::RequestResponseOpenError(O::IncompatibleRequestOrResponseType) => {
                rpc_type_mismatch::<Req, Resp>(node, name, &sname)
            }
            E::RequestResponseOpenError(O::Interrupt) => OpenError::Interrupted {
                service: name.to_string(),
            },
            E::RequestResponseOpenError(O::ExceedsMaxNumberOfNodes) => OpenError::Full {
                service: name.to_string(),
                port: "node",
                max: q.max_nodes,
            },
            E::RequestResponseOpenError(
                O::DoesNotSupportRequestedAmountOfClientRequestLoans
                | O::DoesNotSupportRequestedAmountOfActiveRequestsPerClient
                | O::DoesNotSupportRequestedResponseBufferSize
                | O::DoesNotSupportRequestedAmountOfServers
                | O::DoesNotSupportRequestedAmountOfClients
                | O::DoesNotSupportRequestedAmountOfNodes
                | O::DoesNotSupportRequestedAmountOfBorrowedResponsesPerPendingResponse
                | O::IncompatibleAttributes
                | O::IncompatibleMessagingPattern
                | O::IncompatibleOverflowBehaviorForRequests
                | O::IncompatibleOverflowBehaviorForResponses
                | O::IncompatibleBehaviorForFireAndForgetRequests
                | O::VersionMismatch,
            ) => OpenError::IncompatibleQos {
                service: name.to_string(),
                cause: Box::new(e),
            },
            other => OpenError::Service {
                service: name.to_string(),
                cause: Box::new(other),
            },
        }
    })
}

/// Repairs services that hang in creation (their creator was killed while creating them);
/// see [`crate::sweep`]. True when something was repaired and opening is worth a retry.
fn remove_hung_service(node: &Node, _name: &ServiceName, _pattern: MessagingPattern) -> bool {
    crate::sweep::repair_hung_services(&node.config, Some(&node.inner))
}

pub(crate) fn type_name_of(detail: &TypeDetail) -> String {
    String::from_utf8_lossy(detail.type_name().as_bytes_const()).into_owned()
}

/// Explains an iceoryx2 `IncompatibleTypes`: compares our versioned type name with the one
/// stored in the service.
fn type_mismatch<T: Message>(
    node: &Node,
    name: &str,
    sname: &ServiceName,
    pattern: MessagingPattern,
) -> OpenError {
    let theirs = ipc::Service::details(sname, &node.config, pattern)
        .ok()
        .flatten()
        .map(|d| {
            d.static_details
                .publish_subscribe()
                .message_type_details()
                .payload
        });
    match theirs {
        Some(detail) => classify::<T>(name, &detail),
        None => OpenError::IncompatibleTypes {
            service: name.to_string(),
            what: "incompatible types (the service vanished before it could be inspected)",
        },
    }
}

fn rpc_type_mismatch<Req: Message, Resp: Message>(
    node: &Node,
    name: &str,
    sname: &ServiceName,
) -> OpenError {
    let details = ipc::Service::details(sname, &node.config, MessagingPattern::RequestResponse)
        .ok()
        .flatten();
    let Some(d) = details else {
        return OpenError::IncompatibleTypes {
            service: name.to_string(),
            what: "incompatible request or response type",
        };
    };
    let rr = d.static_details.request_response();
    let req = classify::<Req>(name, &rr.request_message_type_details().payload);
    if !matches!(req, OpenError::IncompatibleTypes { .. }) {
        return req;
    }
    classify::<Resp>(name, &rr.response_message_type_details().payload)
}

/// Compares `T` with the payload `detail` of an existing service.
fn classify<T: Message>(name: &str, detail: &TypeDetail) -> OpenError {
    let theirs = type_name_of(detail);
    let ours = T::TYPE_NAME;
    if theirs != ours {
        return match (split_type_name(ours), split_type_name(&theirs)) {
            (Some((a, _)), Some((b, _))) if a == b => OpenError::IncompatibleVersion {
                service: name.to_string(),
                ours: ours.to_string(),
                theirs,
            },
            _ => OpenError::WrongType {
                service: name.to_string(),
                ours: ours.to_string(),
                theirs,
            },
        };
    }
    let (size, align) = (core::mem::size_of::<T>(), core::mem::align_of::<T>());
    if detail.size() != size || detail.alignment() != align {
        return OpenError::IncompatibleLayout {
            service: name.to_string(),
            type_name: theirs,
            ours_size: size,
            ours_align: align,
            theirs_size: detail.size(),
            theirs_align: detail.alignment(),
        };
    }
    OpenError::IncompatibleTypes {
        service: name.to_string(),
        what: "incompatible types (header or user header differ)",
    }
}
