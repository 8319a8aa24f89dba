//! An IMU driver of your own in a reflex graph.
//!
//! [`ImuSample`] is a message type declared once: `#[derive(Message)]` gives it its
//! iceoryx2 type name, ROS 2 schema, CDR and JSON codecs, Rerun plots and Python class.
//! [`ImuDriver`] is a node: a [`Role`] (name, params, ports, construction) and a
//! [`LoopRole`] (what it does when woken). reflex owns the loop: the wait set, the stop
//! signals, ready and heartbeat reports, per-port statistics.
//!
//! This driver simulates its gyro from the trailer world's true cab pose; a real one
//! would read its device in `on_wake` instead and keep the same ports.

use reflex_message::{Message, SampleHeader};
use reflex_runtime::node::NodeError;
use reflex_runtime::ports::{Input, Output, PortSet};
use reflex_runtime::role::{Cx, LoopRole, Params, Role, RoleError, Setup};
use reflex_runtime::topic::{Topic, TopicSpec};
use reflex_trailer::TrailerState;

/// One IMU reading of the cab: yaw rate and speed over the ground.
#[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "imu_example::ImuSample")]
pub struct ImuSample {
    /// Common header: the tick of the state the reading was taken at.
    pub header: SampleHeader,
    /// Yaw rate, rad/s, counter-clockwise positive, including the configured bias.
    pub yaw_rate: f64,
    /// Speed of the cab's rear axle, m/s.
    pub speed: f64,
}

/// The driver's readings: lossy, like every control stream (the newest value matters).
pub const IMU: Topic<ImuSample> = Topic::new(TopicSpec {
    name: "imu/sample",
    max_publishers: 1,
    max_subscribers: 8,
    subscriber_buffer: 16,
    history: 0,
    lossless: false,
    max_nodes: 16,
});

/// The driver's `[params]`.
#[derive(Debug, Clone, Default, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ImuParams {
    /// Gyro bias added to every yaw rate, rad/s.
    pub bias: f64,
}

impl Params for ImuParams {
    fn validate(&self) -> Result<(), String> {
        if !self.bias.is_finite() || self.bias.abs() > 1.0 {
            return Err(format!("bias = {}: must be within ±1 rad/s", self.bias));
        }
        Ok(())
    }
}

/// The driver's ports: the world's state in, readings out.
#[derive(Debug)]
pub struct ImuPorts {
    state: Input<TrailerState>,
    imu: Output<ImuSample>,
}

/// The `imu-driver` role.
#[derive(Debug)]
pub struct ImuDriver {
    bias: f64,
    rate_hz: f64,
    /// The previous state's trial, tick, heading and cab position.
    last: Option<(u32, u64, f64, [f64; 2])>,
}

impl Role for ImuDriver {
    const NAME: &'static str = "imu-driver";
    const SUMMARY: &'static str = "a simulated cab IMU (yaw rate, speed) from the trailer state";
    type Params = ImuParams;
    type Ports = ImuPorts;

    fn ports(p: &mut PortSet) -> Result<ImuPorts, NodeError> {
        Ok(ImuPorts {
            state: p.input(
                "state",
                reflex_trailer::TRAILER_STATE,
                "the rig's true state",
            )?,
            imu: p.output("imu", IMU, "one reading per state")?,
        })
    }

    fn new(params: ImuParams, setup: &mut Setup) -> Result<Self, RoleError> {
        Ok(Self {
            bias: params.bias,
            rate_hz: setup.rate_hz(),
            last: None,
        })
    }
}

impl LoopRole for ImuDriver {
    fn on_wake(&mut self, p: &mut ImuPorts, cx: &mut Cx) -> Result<(), RoleError> {
        for s in p.state.take()? {
            let (tick, cab) = (s.header.tick, s.cab);
            // A new trial puts the rig somewhere else: no rate across that jump.
            let same_trial = |l: &(u32, u64, f64, [f64; 2])| l.0 == s.trial && l.1 < tick;
            if let Some((_, t0, h0, [x0, y0])) = self.last.filter(same_trial) {
                let dt = (tick - t0) as f64 / self.rate_hz;
                let turn = (cab.heading - h0 + std::f64::consts::PI)
                    .rem_euclid(std::f64::consts::TAU)
                    - std::f64::consts::PI;
                let reading = ImuSample {
                    yaw_rate: turn / dt + self.bias,
                    speed: (cab.x - x0).hypot(cab.y - y0) / dt,
                    ..ImuSample::default()
                };
                p.imu.publish(tick, reading)?;
            }
            self.last = Some((s.trial, tick, cab.heading, [cab.x, cab.y]));
            cx.tick(tick);
        }
        Ok(())
    }
}
