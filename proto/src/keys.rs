//! What each published key carries, for tools that take the traffic as it
//! comes (the recorder, `flatland record`): the message type of a key, the
//! compiled schema, and the message's own stamp.

use prost::Message;

use crate::{Estimate, HopperEstimate, HopperStatus, RigPlan, RigStatus};

/// The compiled `flatland.proto` (a `google.protobuf.FileDescriptorSet`,
/// serialised): what MCAP's `protobuf` schema encoding wants as a schema's
/// data, and what any protobuf library can decode the messages with.
pub const FILE_DESCRIPTOR_SET: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/flatland.fds"));

/// The protobuf package of every message.
pub const PACKAGE: &str = "flatland.v1";

/// The fully qualified message type published on `key` (under any
/// prefix), or `None` for a key this protocol does not publish on:
/// `<prefix>/rig/<rig>/{estimate,plan,goal,status}`,
/// `<prefix>/hopper/<id>/{estimate,status}` and
/// `<prefix>/planner/<id>/load`.
///
/// ```
/// use flatland_proto::keys::message_for_key;
/// assert_eq!(message_for_key("flatland/rig/sim/estimate"), Some("flatland.v1.Estimate"));
/// assert_eq!(message_for_key("lab/a/hopper/h1/status"), Some("flatland.v1.HopperStatus"));
/// assert_eq!(message_for_key("flatland/planner/alive/x"), None);
/// ```
pub fn message_for_key(key: &str) -> Option<&'static str> {
    let mut parts = key.rsplit('/');
    let what = parts.next()?;
    let _name = parts.next()?;
    let kind = parts.next()?;
    Some(match (kind, what) {
        ("rig", "estimate") => "flatland.v1.Estimate",
        ("rig", "plan") => "flatland.v1.RigPlan",
        ("rig", "goal") => "flatland.v1.RigGoal",
        ("rig", "status") => "flatland.v1.RigStatus",
        ("hopper", "estimate") => "flatland.v1.HopperEstimate",
        ("hopper", "status") => "flatland.v1.HopperStatus",
        ("planner", "load") => "flatland.v1.PlannerLoad",
        _ => return None,
    })
}

/// The sender's own stamp of a message, s on the sender's clock, where the
/// type has one (a plan's is its estimate's stamp); `None` for a goal, or
/// bytes that do not decode. The payload is decoded only for this field.
pub fn stamp_of(message: &str, payload: &[u8]) -> Option<f64> {
    if payload.len() > crate::MAX_PAYLOAD {
        return None;
    }
    let stamp = match message {
        "flatland.v1.Estimate" => Estimate::decode(payload).ok()?.stamp,
        "flatland.v1.RigPlan" => RigPlan::decode(payload).ok()?.plan?.state_stamp,
        "flatland.v1.RigStatus" => RigStatus::decode(payload).ok()?.stamp,
        "flatland.v1.HopperEstimate" => HopperEstimate::decode(payload).ok()?.stamp,
        "flatland.v1.HopperStatus" => HopperStatus::decode(payload).ok()?.stamp,
        _ => return None,
    };
    stamp.is_finite().then_some(stamp)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_descriptor_set_holds_every_published_type() {
        let fds = prost_types_lite::decode(FILE_DESCRIPTOR_SET);
        for name in [
            "Estimate",
            "RigPlan",
            "RigGoal",
            "RigStatus",
            "HopperEstimate",
            "HopperStatus",
            "PlannerLoad",
        ] {
            assert!(fds.contains(&name.to_string()), "{name} not in {fds:?}");
        }
    }

    #[test]
    fn stamps_come_from_the_message() {
        let e = Estimate {
            stamp: 12.5,
            ..Estimate::default()
        };
        assert_eq!(
            stamp_of("flatland.v1.Estimate", &e.encode_to_vec()),
            Some(12.5)
        );
        assert_eq!(stamp_of("flatland.v1.RigGoal", &[]), None);
        assert_eq!(stamp_of("flatland.v1.Estimate", &[0xff, 0xff]), None);
    }

    /// Just enough of descriptor.proto to list the message names of the
    /// one file (FileDescriptorSet.file = 1, FileDescriptorProto.message_type
    /// = 4, DescriptorProto.name = 1).
    mod prost_types_lite {
        use prost::Message;

        #[derive(Clone, PartialEq, Message)]
        struct Set {
            #[prost(message, repeated, tag = "1")]
            file: Vec<File>,
        }
        #[derive(Clone, PartialEq, Message)]
        struct File {
            #[prost(string, optional, tag = "2")]
            package: Option<String>,
            #[prost(message, repeated, tag = "4")]
            message_type: Vec<Descriptor>,
        }
        #[derive(Clone, PartialEq, Message)]
        struct Descriptor {
            #[prost(string, optional, tag = "1")]
            name: Option<String>,
        }

        pub fn decode(bytes: &[u8]) -> Vec<String> {
            let set = Set::decode(bytes).unwrap();
            set.file
                .iter()
                .filter(|f| f.package.as_deref() == Some("flatland.v1"))
                .flat_map(|f| f.message_type.iter().filter_map(|m| m.name.clone()))
                .collect()
        }
    }
}
