//! A steered rig's command, for the unit tests: what a world crate declares.

use reflex_message::{Message, SampleHeader};
use reflex_runtime::actuation::Actuation;

/// Steering angle and normalized throttle, the drive.
#[derive(Debug, Clone, Copy, Default, PartialEq, Message, Actuation)]
#[repr(C)]
#[message(type_name = "reflex::TestRigCommand")]
pub struct RigCommand {
    /// Common header.
    pub header: SampleHeader,
    /// Steering angle, rad.
    #[control(unit = "rad", limit = std::f64::consts::FRAC_PI_6)]
    pub steering: f64,
    /// Throttle, −1 to 1.
    #[control(unit = "1", limit = 1.0, drive)]
    pub throttle: f64,
}
