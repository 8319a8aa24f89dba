//! Sample types: one `#[repr(C)]`, fixed-size `#[derive(Message)]` type per stream.
//!
//! Every sample starts with a [`SampleHeader`]. The `type_name`s are part of the wire
//! contract: other languages (the Python taps, `iox2`) match streams by these names and by
//! the field layout, so renaming a type or reordering its fields is a breaking change.

use reflex_message::Message;

pub use reflex_message::{SampleHeader, Stamped};

/// A planar pose: position in metres, heading in radians (counter-clockwise from +x).
#[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "reflex::Pose2")]
pub struct Pose2 {
    /// x position, m.
    pub x: f64,
    /// y position, m.
    pub y: f64,
    /// Heading, rad.
    pub heading: f64,
}

/// How a trial stands, as carried in a world state's `outcome` and [`TrialResult::outcome`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
#[repr(u32)]
pub enum TrialOutcome {
    /// The trial is still going.
    Running = 0,
    /// The goal was reached.
    Success = 1,
    /// A failure condition was hit (for the trailer: an angle passed its limit).
    Failure = 2,
    /// The trial ran out of ticks.
    Timeout = 3,
}

impl TrialOutcome {
    /// Decodes the wire value; unknown values read as `None`.
    pub fn from_code(code: u32) -> Option<Self> {
        match code {
            0 => Some(Self::Running),
            1 => Some(Self::Success),
            2 => Some(Self::Failure),
            3 => Some(Self::Timeout),
            _ => None,
        }
    }

    /// The wire value.
    pub fn code(self) -> u32 {
        self as u32
    }

    /// Whether the trial has ended.
    pub fn is_terminal(self) -> bool {
        self != Self::Running
    }

    /// The name used in `summary.json`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Running => "running",
            Self::Success => "success",
            Self::Failure => "failure",
            Self::Timeout => "timeout",
        }
    }
}

/// One finished trial (stream `world/trials`), published by the world simulation.
#[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "reflex::TrialResult")]
pub struct TrialResult {
    /// Common header; `tick` is the trial's last tick.
    pub header: SampleHeader,
    /// Trial number, starting at 1.
    pub trial: u32,
    /// A terminal [`TrialOutcome`] code.
    pub outcome: u32,
    /// Ticks the trial lasted.
    pub ticks: u32,
    /// Successes so far, this trial included.
    pub successes: u32,
}

/// Lifecycle states a node reports in [`NodeStatus::state`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum LifecycleState {
    /// Ports are open; the node can take tick 0.
    Ready = 1,
    /// The node finished its work (the clock node: the trial or tick budget is spent).
    Done = 2,
    /// A learner wrote the hand-over checkpoint the launcher asked for.
    CheckpointWritten = 3,
    /// The supervisor switched learner authority; `ticks_processed` is the first tick
    /// decided under it.
    Authorized = 4,
    /// A heartbeat, about once a second while the node handles ticks, with its
    /// `ticks_processed` (what `reflex ps` shows).
    Running = 5,
}

/// A node's lifecycle report to the launcher (stream `graph/status`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "reflex::NodeStatus")]
pub struct NodeStatus {
    /// Common header.
    pub header: SampleHeader,
    /// Index of the node in the graph file.
    pub node_index: u32,
    /// A [`LifecycleState`] code.
    pub state: u32,
    /// Ticks the node has processed so far.
    pub ticks_processed: u64,
}

/// Commands the launcher sends in [`GraphControl::command`]. Every command after `Start`
/// implies the graph has started (the topic keeps only the last one for late joiners).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum ControlCommand {
    /// Every node is ready: the clock node may publish tick 0.
    Start = 1,
    /// Node `node_index`, incarnation `incarnation`: write your state to your hand-over
    /// checkpoint now and report [`LifecycleState::CheckpointWritten`].
    Checkpoint = 2,
    /// From the next tick on, the learner commands of node `node_index` that count are
    /// those of `incarnation`; the supervisor acknowledges with
    /// [`LifecycleState::Authorized`], and other incarnations of that node stand down.
    Authorize = 3,
    /// The run is ending: the nodes are about to be stopped, clock first. Watchdogs stop
    /// acting on the silence that follows.
    Stop = 4,
}

/// The launcher's commands to the graph (stream `graph/control`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "reflex::GraphControl")]
pub struct GraphControl {
    /// Common header.
    pub header: SampleHeader,
    /// A [`ControlCommand`] code.
    pub command: u32,
    /// The node the command is about (`Checkpoint`, `Authorize`).
    pub target_node: u32,
    /// The incarnation of that node the command is about.
    pub target_incarnation: u32,
    /// Reserved; always 0.
    pub reserved: u32,
}

/// The safety rules, as carried in [`SafetyEvent::rule`]; each code is one bit, so a set
/// of rules is their OR. The codes and names are part of the wire contract.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum SafetyRule {
    /// A value was outside its range and was clamped.
    Clamp = 1 << 0,
    /// The learner's command was missing or stale; the last one was held or the safe
    /// command went out.
    StaleCommand = 1 << 1,
    /// A NaN or infinite value; the safe command went out.
    NonFinite = 1 << 2,
    /// The command changed faster than the rate limit allows and was limited.
    RateLimit = 1 << 3,
    /// The sensor data was stale; the safe command went out.
    StaleSensor = 1 << 4,
    /// A hitch angle beyond the jackknife limit: stop.
    Jackknife = 1 << 5,
    /// An obstacle nearer than the proximity limit: no forward motion.
    Proximity = 1 << 6,
    /// The e-stop is engaged: the safe command until it is released.
    EStop = 1 << 7,
    /// The actuator bridge had no command for too long and went to neutral on its own.
    Watchdog = 1 << 8,
    /// A command from a publisher that is not one of the graph's learners: dropped.
    /// Counted per sample, with one event per such publisher.
    ForeignCommand = 1 << 9,
}

impl SafetyRule {
    /// Every rule, in code order.
    pub const ALL: [SafetyRule; 10] = [
        Self::Clamp,
        Self::StaleCommand,
        Self::NonFinite,
        Self::RateLimit,
        Self::StaleSensor,
        Self::Jackknife,
        Self::Proximity,
        Self::EStop,
        Self::Watchdog,
        Self::ForeignCommand,
    ];

    /// The wire code (one bit).
    pub fn code(self) -> u32 {
        self as u32
    }

    /// The rule for a code.
    pub fn from_code(code: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|r| r.code() == code)
    }

    /// The name in graph files, `summary.json` and logs.
    pub fn name(self) -> &'static str {
        match self {
            Self::Clamp => "clamp",
            Self::StaleCommand => "stale_command",
            Self::NonFinite => "non_finite",
            Self::RateLimit => "rate_limit",
            Self::StaleSensor => "stale_sensor",
            Self::Jackknife => "jackknife",
            Self::Proximity => "proximity",
            Self::EStop => "estop",
            Self::Watchdog => "watchdog",
            Self::ForeignCommand => "foreign_command",
        }
    }
}

/// One intervention of the safety layer (stream `safety/events`): which rule changed the
/// command of which tick. Published by the safety supervisor, and by the actuator bridge
/// when its watchdog fires. The command itself, as proposed and as approved, is on
/// `learner/command` and `actuator/command` under the same tick, in the world's own type
/// (the supervisor publishes a tick's events before its command).
#[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "reflex::SafetyEvent")]
pub struct SafetyEvent {
    /// Common header; `tick` is the tick of the command that was changed.
    pub header: SampleHeader,
    /// A [`SafetyRule`] code.
    pub rule: u32,
    /// 1 if there was a learner command to check, 0 if it was missing.
    pub had_command: u32,
}

/// How far the recorder has got (stream `recorder/progress`), published after each of its
/// polls. A lockstep clock holds the loop while the recorder is too far behind, so that its
/// queues never overflow: a training run's recording is complete however loaded the
/// machine is ([`crate::recorder_pacing`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "reflex::RecorderProgress")]
pub struct RecorderProgress {
    /// Common header; `tick` is the newest tick of any sample the recorder has taken off
    /// its queues.
    pub header: SampleHeader,
    /// Samples taken off its queues so far, on every topic.
    pub drained: u64,
}

/// E-stop commands in [`EStop::engage`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum EStopCommand {
    /// Release a latched e-stop.
    Release = 0,
    /// Engage the e-stop; it latches until released.
    Engage = 1,
}

/// An operator's e-stop (stream `safety/estop`). Engaging latches: the supervisor sends only
/// the safe command until a release arrives. The topic keeps the last message for late
/// subscribers, so a restarted supervisor comes back latched.
#[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "reflex::EStop")]
pub struct EStop {
    /// Common header.
    pub header: SampleHeader,
    /// An [`EStopCommand`] code.
    pub engage: u32,
    /// Reserved; always 0.
    pub reserved: u32,
    /// Who or why, UTF-8, NUL-padded.
    pub reason: [u8; 32],
}

impl EStop {
    /// The reason as text (up to the first NUL).
    pub fn reason_text(&self) -> String {
        let end = self.reason.iter().position(|&b| b == 0).unwrap_or(32);
        String::from_utf8_lossy(&self.reason[..end]).into_owned()
    }

    /// Sets the reason, cut to 32 bytes at a character boundary.
    pub fn set_reason(&mut self, text: &str) {
        self.reason = [0; 32];
        let mut end = text.len().min(32);
        while !text.is_char_boundary(end) {
            end -= 1;
        }
        self.reason[..end].copy_from_slice(&text.as_bytes()[..end]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::size_of;
    use reflex_message::ZeroCopySend;

    #[test]
    fn layouts_are_fixed_and_padding_free() {
        // These sizes are part of the cross-language contract; a change here is breaking.
        assert_eq!(size_of::<SampleHeader>(), 32);
        assert_eq!(size_of::<TrialResult>(), 48);
        assert_eq!(size_of::<NodeStatus>(), 48);
        assert_eq!(size_of::<GraphControl>(), 48);
        assert_eq!(size_of::<SafetyEvent>(), 32 + 8);
        assert_eq!(size_of::<EStop>(), 32 + 8 + 32);
    }

    #[test]
    fn type_names_are_stable() {
        // SAFETY: `type_name` is only marked unsafe because a wrong name breaks cross-process
        // type checks; reading it is harmless.
        let names = unsafe {
            [
                <TrialResult as ZeroCopySend>::type_name(),
                <NodeStatus as ZeroCopySend>::type_name(),
                <GraphControl as ZeroCopySend>::type_name(),
                <SafetyEvent as ZeroCopySend>::type_name(),
                <EStop as ZeroCopySend>::type_name(),
            ]
        };
        assert_eq!(
            names,
            [
                "reflex::TrialResult",
                "reflex::NodeStatus",
                "reflex::GraphControl",
                "reflex::SafetyEvent",
                "reflex::EStop",
            ]
        );
    }

    #[test]
    fn safety_rules_and_estop_reasons() {
        for r in SafetyRule::ALL {
            assert_eq!(SafetyRule::from_code(r.code()), Some(r));
            assert_eq!(r.code().count_ones(), 1);
        }
        assert_eq!(SafetyRule::from_code(3), None);
        let mut e = EStop::default();
        e.set_reason("operator: ålesund bench test, far too long to fit");
        assert!(e.reason_text().starts_with("operator: ålesund"));
        assert!(e.reason_text().len() <= 32);
    }

    #[test]
    fn outcome_codes_round_trip() {
        for o in [
            TrialOutcome::Running,
            TrialOutcome::Success,
            TrialOutcome::Failure,
            TrialOutcome::Timeout,
        ] {
            assert_eq!(TrialOutcome::from_code(o.code()), Some(o));
        }
        assert_eq!(TrialOutcome::from_code(99), None);
    }
}
