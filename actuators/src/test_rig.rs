//! A steered rig's command, for the unit tests: what a world crate declares.

use reflex_message::{Message, SampleHeader};
use reflex_runtime::actuation::{Actuation, Control};

/// Steering angle and normalized throttle, the drive.
#[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "reflex::TestRigCommand")]
pub struct RigCommand {
    /// Common header.
    pub header: SampleHeader,
    /// Steering angle, rad.
    pub steering: f64,
    /// Throttle, −1 to 1.
    pub throttle: f64,
}

impl Actuation for RigCommand {
    const CONTROLS: &'static [Control] = &[
        Control {
            name: "steering",
            unit: "rad",
            limit: std::f64::consts::FRAC_PI_6, // 30°
        },
        Control {
            name: "throttle",
            unit: "1",
            limit: 1.0,
        },
    ];
    const DRIVE: usize = 1;
    fn get(&self, i: usize) -> f64 {
        [self.steering, self.throttle][i]
    }
    fn set(&mut self, i: usize, v: f64) {
        *[&mut self.steering, &mut self.throttle][i] = v;
    }
}
