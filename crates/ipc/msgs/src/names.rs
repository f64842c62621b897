//! Service names: one [`Namespace`] per arm instance builds every name.

use core::fmt;
use core::marker::PhantomData;

use crate::qos::RpcQos;
use crate::{
    qos, ArmKinematics, DynamicsOutput, Event, Heartbeat, Message, ModuleCommand, ModuleState,
    PlannerReply, PlannerRequest, TrajectorySegment, MAX_UNITS,
};

/// Why a name was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum NameError {
    /// The arm name is empty, too long or has characters other than ASCII letters, digits, `-`.
    #[error("arm name {name:?}: use 1 to {max} ASCII letters, digits or '-' (no '_', no '/')")]
    BadArm {
        /// The refused name.
        name: String,
        /// Longest allowed name.
        max: usize,
    },
    /// A module number outside 1..=MAX_UNITS.
    #[error("module {k} does not exist: modules are numbered 1 to {max}")]
    BadModule {
        /// The refused number.
        k: usize,
        /// Largest module number.
        max: usize,
    },
    /// A service name iceoryx2 would refuse.
    #[error("service name {name:?}: must be 1 to 255 bytes and must not start with \"iox2://\"")]
    BadService {
        /// The refused name.
        name: String,
    },
}

/// The namespace of one arm instance: every service of the arm is called `pbt/<arm>/…`, and
/// every shared-memory file of the arm starts with [`Namespace::domain`], so two arms (or two
/// test runs) on one machine never meet.
///
/// ```
/// let ns = pbt_msgs::Namespace::new("left")?;
/// assert_eq!(ns.module_state(2)?.name(), "pbt/left/module/2/state");
/// assert_eq!(ns.resolve("kinematics"), "pbt/left/kinematics");
/// assert_eq!(ns.domain(), "iox2_pbt_left_");
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Namespace {
    arm: String,
}

impl Namespace {
    /// Longest arm name.
    pub const MAX_LEN: usize = 64;

    /// Checks and wraps an arm name: 1 to [`Namespace::MAX_LEN`] ASCII letters, digits or `-`.
    ///
    /// `_` is excluded so that no domain prefix is a prefix of another's (`a_` vs `a-b_`).
    pub fn new(arm: &str) -> Result<Self, NameError> {
        let ok = !arm.is_empty()
            && arm.len() <= Self::MAX_LEN
            && arm.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-');
        if !ok {
            return Err(NameError::BadArm {
                name: arm.to_string(),
                max: Self::MAX_LEN,
            });
        }
        Ok(Self {
            arm: arm.to_string(),
        })
    }

    /// The namespace of an arm config's `name` (`two_module_arm` → `two-module-arm`): `_` and
    /// other characters a namespace cannot hold become `-`.
    pub fn for_arm(name: &str) -> Result<Self, NameError> {
        let mapped: String = name
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '-' {
                    c
                } else {
                    '-'
                }
            })
            .collect();
        Self::new(&mapped)
    }

    /// The arm name.
    pub fn arm(&self) -> &str {
        &self.arm
    }

    /// Common prefix of the arm's service names, `pbt/<arm>/`.
    pub fn root(&self) -> String {
        format!("pbt/{}/", self.arm)
    }

    /// The iceoryx2 domain (file prefix) of the arm, `iox2_pbt_<arm>_`: every file under
    /// `/dev/shm` and in the arm's iceoryx2 root (`/tmp/pbt-<uid>/<arm>/`) starts with it. Another language must set the
    /// same prefix in its iceoryx2 config (`config.global.prefix`) to see the arm.
    pub fn domain(&self) -> String {
        format!("iox2_pbt_{}_", self.arm)
    }

    /// `pbt/<arm>/<rest>` as a typed topic.
    fn topic<T: Message>(&self, rest: &str) -> Topic<T> {
        Topic {
            name: format!("pbt/{}/{rest}", self.arm),
            _type: PhantomData,
        }
    }

    fn check_module(k: usize) -> Result<(), NameError> {
        if (1..=MAX_UNITS).contains(&k) {
            Ok(())
        } else {
            Err(NameError::BadModule { k, max: MAX_UNITS })
        }
    }

    /// `pbt/<arm>/module/<k>/state`, k from 1.
    pub fn module_state(&self, k: usize) -> Result<Topic<ModuleState>, NameError> {
        Self::check_module(k)?;
        Ok(self.topic(&format!("module/{k}/state")))
    }

    /// `pbt/<arm>/module/<k>/command`, k from 1.
    pub fn module_command(&self, k: usize) -> Result<Topic<ModuleCommand>, NameError> {
        Self::check_module(k)?;
        Ok(self.topic(&format!("module/{k}/command")))
    }

    /// `pbt/<arm>/host/state`: the host arm's measured joints.
    pub fn host_state(&self) -> Topic<crate::HostState> {
        self.topic("host/state")
    }

    /// `pbt/<arm>/host/command`: the host arm's joint setpoints.
    pub fn host_command(&self) -> Topic<crate::HostCommand> {
        self.topic("host/command")
    }

    /// `pbt/<arm>/gripper/command`: where the gripper's fingers should go.
    pub fn gripper_command(&self) -> Topic<crate::GripperCommand> {
        self.topic("gripper/command")
    }

    /// `pbt/<arm>/gripper/state`: the gripper as measured.
    pub fn gripper_state(&self) -> Topic<crate::GripperState> {
        self.topic("gripper/state")
    }

    /// `pbt/<arm>/world/state`: the world as a whole.
    pub fn world_state(&self) -> Topic<crate::WorldState> {
        self.topic("world/state")
    }

    /// `pbt/<arm>/lockstep/turn/<stage>`: whose turn it is in a lockstep run, one topic per
    /// stage (`STAGE_*`), so that a turn wakes only the processes whose turn it is.
    pub fn lockstep_turn(&self, stage: u8) -> Topic<crate::LockstepTurn> {
        self.topic(&format!("lockstep/turn/{stage}"))
    }

    /// `pbt/<arm>/lockstep/done`: the participants' reports in a lockstep run.
    pub fn lockstep_done(&self) -> Topic<crate::LockstepDone> {
        self.topic("lockstep/done")
    }

    /// `pbt/<arm>/kinematics`.
    pub fn kinematics(&self) -> Topic<ArmKinematics> {
        self.topic("kinematics")
    }

    /// `pbt/<arm>/dynamics`.
    pub fn dynamics(&self) -> Topic<DynamicsOutput> {
        self.topic("dynamics")
    }

    /// `pbt/<arm>/trajectory`.
    pub fn trajectory(&self) -> Topic<TrajectorySegment> {
        self.topic("trajectory")
    }

    /// `pbt/<arm>/heartbeat`, shared by every node of the arm.
    pub fn heartbeat(&self) -> Topic<Heartbeat> {
        self.topic("heartbeat")
    }

    /// `pbt/<arm>/events`, shared by every node of the arm.
    pub fn events(&self) -> Topic<Event> {
        self.topic("events")
    }

    /// `pbt/<arm>/module/<k>/driver`, request-response: the module's driver host (swap, reset,
    /// status), k from 1.
    pub fn module_driver(
        &self,
        k: usize,
    ) -> Result<RpcTopic<crate::DriverRequest, crate::DriverReply>, NameError> {
        Self::check_module(k)?;
        Ok(RpcTopic {
            name: format!("pbt/{}/module/{k}/driver", self.arm),
            qos: crate::DRIVER_RPC,
            _types: PhantomData,
        })
    }

    /// `pbt/<arm>/planner`, request-response.
    pub fn planner(&self) -> RpcTopic<PlannerRequest, PlannerReply> {
        RpcTopic {
            name: format!("pbt/{}/planner", self.arm),
            qos: qos::PLANNER,
            _types: PhantomData,
        }
    }

    /// A full service name for a name relative to the arm (`module/2/state`), or the name
    /// itself when it already starts with `pbt/`.
    pub fn resolve(&self, topic: &str) -> String {
        let topic = topic.trim_start_matches('/');
        if topic.starts_with("pbt/") {
            topic.to_string()
        } else {
            format!("pbt/{}/{topic}", self.arm)
        }
    }

    /// The part of `service` after `pbt/<arm>/`, `None` when it belongs to no topic of this arm.
    pub fn relative<'a>(&self, service: &'a str) -> Option<&'a str> {
        service
            .strip_prefix("pbt/")?
            .strip_prefix(self.arm.as_str())?
            .strip_prefix('/')
    }
}

impl fmt::Display for Namespace {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.arm)
    }
}

/// A publish-subscribe service name bound to its message type (and so to its QoS, `T::QOS`).
pub struct Topic<T: Message> {
    name: String,
    _type: PhantomData<fn() -> T>,
}

impl<T: Message> Topic<T> {
    /// A topic outside the standard names (tools, tests, an old message version).
    pub fn custom(name: &str) -> Result<Self, NameError> {
        check_service_name(name)?;
        Ok(Self {
            name: name.to_string(),
            _type: PhantomData,
        })
    }

    /// The full service name.
    pub fn name(&self) -> &str {
        &self.name
    }
}

impl<T: Message> Clone for Topic<T> {
    fn clone(&self) -> Self {
        Self {
            name: self.name.clone(),
            _type: PhantomData,
        }
    }
}

impl<T: Message> fmt::Debug for Topic<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Topic<{}>({:?})", T::TYPE_NAME, self.name)
    }
}

/// A request-response service name bound to its request and response types and QoS.
pub struct RpcTopic<Req: Message, Resp: Message> {
    name: String,
    qos: RpcQos,
    _types: PhantomData<fn() -> (Req, Resp)>,
}

impl<Req: Message, Resp: Message> RpcTopic<Req, Resp> {
    /// A request-response service outside the standard names.
    pub fn custom(name: &str, qos: RpcQos) -> Result<Self, NameError> {
        check_service_name(name)?;
        Ok(Self {
            name: name.to_string(),
            qos,
            _types: PhantomData,
        })
    }

    /// The full service name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The settings the service is built with.
    pub fn qos(&self) -> RpcQos {
        self.qos
    }
}

impl<Req: Message, Resp: Message> Clone for RpcTopic<Req, Resp> {
    fn clone(&self) -> Self {
        Self {
            name: self.name.clone(),
            qos: self.qos,
            _types: PhantomData,
        }
    }
}

impl<Req: Message, Resp: Message> fmt::Debug for RpcTopic<Req, Resp> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "RpcTopic<{}, {}>({:?})",
            Req::TYPE_NAME,
            Resp::TYPE_NAME,
            self.name
        )
    }
}

fn check_service_name(name: &str) -> Result<(), NameError> {
    if name.is_empty() || name.len() > 255 || name.starts_with("iox2://") {
        return Err(NameError::BadService {
            name: name.to_string(),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_follow_the_scheme() {
        let ns = Namespace::new("arm-1").unwrap();
        assert_eq!(
            ns.module_state(1).unwrap().name(),
            "pbt/arm-1/module/1/state"
        );
        assert_eq!(
            ns.module_command(8).unwrap().name(),
            "pbt/arm-1/module/8/command"
        );
        assert_eq!(ns.kinematics().name(), "pbt/arm-1/kinematics");
        assert_eq!(ns.dynamics().name(), "pbt/arm-1/dynamics");
        assert_eq!(ns.trajectory().name(), "pbt/arm-1/trajectory");
        assert_eq!(ns.heartbeat().name(), "pbt/arm-1/heartbeat");
        assert_eq!(ns.events().name(), "pbt/arm-1/events");
        assert_eq!(ns.planner().name(), "pbt/arm-1/planner");
        assert!(ns.module_state(0).is_err());
        assert!(ns.module_state(9).is_err());
    }

    #[test]
    fn arm_names_are_checked_and_domains_prefix_free() {
        for bad in ["", "a_b", "a/b", "a b", &"x".repeat(65)] {
            assert!(Namespace::new(bad).is_err(), "{bad:?}");
        }
        let a = Namespace::new("a").unwrap().domain();
        let ab = Namespace::new("a-b").unwrap().domain();
        assert!(!ab.starts_with(&a));
    }

    #[test]
    fn resolve_and_relative_are_inverse() {
        let ns = Namespace::new("left").unwrap();
        let full = ns.resolve("module/3/state");
        assert_eq!(full, "pbt/left/module/3/state");
        assert_eq!(ns.resolve(&full), full);
        assert_eq!(ns.relative(&full), Some("module/3/state"));
        assert_eq!(ns.relative("pbt/right/kinematics"), None);
        assert_eq!(ns.relative("pbt/left-2/kinematics"), None);
    }
}
