//! A binary's topic catalogue: the framework's topics ([`crate::topics::FRAMEWORK`]), then
//! every topic a registered role's ports bind to by default. Nothing here is written out:
//! a world or learner crate declares its topics once, as the defaults of its ports, and
//! the catalogue (docs tables, Python types, exec nodes' topic names) follows from that.

use reflex_message::MessageType;

use crate::role::RoleSpec;
use crate::topic::TopicSpec;
use crate::topics;

/// One topic of the catalogue.
#[derive(Debug, Clone)]
pub struct CatalogueTopic {
    /// Its name and limits.
    pub spec: TopicSpec,
    /// Its message type.
    pub message: MessageType,
}

/// The catalogue of a binary whose roles are `roles`: the framework's topics first, then
/// the roles' in registration order, each topic once per message type. A name can carry
/// several types: the actuation path's topics carry each world's command type.
pub fn of_roles(roles: &[RoleSpec]) -> Vec<CatalogueTopic> {
    let mut out: Vec<CatalogueTopic> = topics::FRAMEWORK
        .iter()
        .map(|e| CatalogueTopic {
            spec: e.spec,
            message: e.message_type().clone(),
        })
        .collect();
    for port in roles.iter().flat_map(|r| (r.ports)()) {
        let known = |c: &CatalogueTopic| {
            c.spec.name == port.default_topic() && c.message.type_name == port.message.type_name
        };
        if !out.iter().any(known) {
            out.push(CatalogueTopic {
                spec: port.spec,
                message: port.message,
            });
        }
    }
    out
}

/// Every distinct message type of `catalogue`, in its order.
pub fn message_types(catalogue: &[CatalogueTopic]) -> Vec<&MessageType> {
    let mut out: Vec<&MessageType> = Vec::new();
    for c in catalogue {
        if !out.iter().any(|o| o.type_name == c.message.type_name) {
            out.push(&c.message);
        }
    }
    out
}
