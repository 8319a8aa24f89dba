//! A world's command: the controls its actuators take, each with a name, a unit and a
//! bound. One type carries a command along the whole actuation path: the learner proposes
//! it on `learner/command`, the safety supervisor approves it on `actuator/command`, and
//! the actuator bridge reports it as applied on `actuator/applied`. A field means the same
//! thing in every world, because every world has its own type (the trailer's steering
//! angle, the TurtleBot3's yaw rate); the framework's nodes reach the values through
//! [`Actuation`], never through field names. A world declares its controls on the
//! fields, once: `#[derive(Actuation)]` with `#[control(unit = "m/s", limit = 0.5,
//! drive)]` on each control field (see `reflex_derive`).

use crate::message::Message;
use crate::topic::{Topic, TopicSpec};
use crate::topics;
pub use reflex_derive::Actuation;

/// One control of a world's command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Control {
    /// The field's name; the supervisor's `max` and `max_step` tables are keyed by it.
    pub name: &'static str,
    /// Its unit ("rad", "m/s").
    pub unit: &'static str,
    /// The default bound the supervisor holds it to: |value| ≤ this.
    pub limit: f64,
}

/// A world's command type. All-zero (`Default`) is the safe command: stopped, nothing
/// commanded.
pub trait Actuation: Message + Copy + Default + Send + 'static {
    /// The controls, in the order [`Actuation::get`] and [`Actuation::set`] index them.
    const CONTROLS: &'static [Control];
    /// The control that moves the vehicle along its heading, positive forward: the one the
    /// proximity rule takes away and the jackknife rule checks for motion.
    const DRIVE: usize;
    /// Control `i`'s value (`i < CONTROLS.len()`).
    fn get(&self, i: usize) -> f64;
    /// Sets control `i`.
    fn set(&mut self, i: usize, value: f64);

    /// Whether every control's value is finite (without collecting them: the supervisor
    /// and the bridge ask every tick).
    fn all_finite(&self) -> bool {
        (0..Self::CONTROLS.len()).all(|i| self.get(i).is_finite())
    }

    /// Every control's value, in [`Actuation::CONTROLS`] order.
    fn values(&self) -> Vec<f64> {
        (0..Self::CONTROLS.len()).map(|i| self.get(i)).collect()
    }

    /// The command with these values (missing ones 0), header unset.
    fn from_values(values: &[f64]) -> Self {
        let mut c = Self::default();
        for (i, v) in values.iter().take(Self::CONTROLS.len()).enumerate() {
            c.set(i, *v);
        }
        c
    }

    /// This command as a world may apply it: a non-finite control is 0 (the safe value),
    /// the rest clamped to ±their limit. Simulations apply commands through it, whoever
    /// published them.
    fn within_limits(&self) -> Self {
        let mut c = *self;
        for (i, control) in Self::CONTROLS.iter().enumerate() {
            let v = self.get(i);
            c.set(
                i,
                if v.is_finite() {
                    v.clamp(-control.limit, control.limit)
                } else {
                    0.0
                },
            );
        }
        c
    }

    /// The index of the control named `name`.
    fn control(name: &str) -> Option<usize> {
        Self::CONTROLS.iter().position(|c| c.name == name)
    }

    /// The controls as "name (unit)", for messages.
    fn describe_controls() -> String {
        Self::CONTROLS
            .iter()
            .map(|c| format!("{} ({})", c.name, c.unit))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// Learner → supervisor: the proposed command. Two publishers, so a replacement learner
/// can run beside the old one during a hot-swap.
pub const LEARNER_COMMAND: TopicSpec = topics::control_stream("learner/command", 2);

/// Supervisor → bridge: the approved command. Exactly one publisher: only the safety
/// supervisor can command the actuators.
pub const ACTUATOR_COMMAND: TopicSpec = topics::control_stream("actuator/command", 1);

/// Bridge → simulation (or the vehicle's own report): the command as applied.
pub const ACTUATOR_APPLIED: TopicSpec = topics::control_stream("actuator/applied", 1);

/// `learner/command`, carrying the world's command type `C`.
pub const fn proposed<C: Actuation>() -> Topic<C> {
    Topic::new(LEARNER_COMMAND)
}

/// `actuator/command`, carrying the world's command type `C`.
pub const fn approved<C: Actuation>() -> Topic<C> {
    Topic::new(ACTUATOR_COMMAND)
}

/// `actuator/applied`, carrying the world's command type `C`.
pub const fn applied<C: Actuation>() -> Topic<C> {
    Topic::new(ACTUATOR_APPLIED)
}
