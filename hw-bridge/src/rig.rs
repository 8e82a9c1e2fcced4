//! The [`Rig`] trait: what the bridge needs of a rig, simulated or real.

/// A camera measurement of the disk's pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    /// Exposure time on the rig's clock, s.
    pub stamp: f64,
    /// Centre x, cm (F_w).
    pub x: f64,
    /// Centre y, cm.
    pub y: f64,
    /// Orientation, rad (any turn count).
    pub phi: f64,
}

/// The batter's encoder reading.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Joint {
    /// Angle from +x, rad.
    pub theta: f64,
    /// Velocity, rad/s.
    pub theta_dot: f64,
}

/// Why a rig could not give a reading.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RigFault {
    /// No encoder reading for too long.
    #[error("encoder silent for {ms:.0} ms")]
    EncoderSilent {
        /// Time since the last reading, ms.
        ms: f64,
    },
    /// The rig's I/O failed.
    #[error("rig I/O: {0}")]
    Io(String),
}

/// A rig: a camera that sees the disk, a batter motor with an encoder, and
/// a monotonic clock. The bridge's 1 kHz loop calls, each tick: `wait_until`
/// the tick's time, `joint`, `next_frame` until `None`, then `command`.
/// No method may block on anything but the clock (a shared simulated
/// table's clock is its slower bridge's: `flatland_sim::SimTable`).
pub trait Rig: Send {
    /// The rig's monotonic clock, s.
    fn now(&self) -> f64;
    /// Return at rig time `t` (a simulated rig advances its physics to `t`).
    fn wait_until(&mut self, t: f64);
    /// The latest encoder reading.
    fn joint(&mut self) -> Result<Joint, RigFault>;
    /// The next camera frame received since the last call, oldest first.
    fn next_frame(&mut self) -> Option<Frame>;
    /// Apply `torque` (N m) until the next command.
    fn command(&mut self, torque: f64);
    /// The loop thread's `SCHED_FIFO` priority when the bridge's config
    /// names none ([`crate::BridgeConfig::realtime_priority`]): 50 for a
    /// rig whose physics does not wait for the loop (hardware). The
    /// simulated rigs say 0: their physics advances in the loop's own
    /// calls, and on a shared test machine a real-time thread would be
    /// testing the machine's scheduler, not the bridge.
    fn default_realtime_priority(&self) -> u8 {
        50
    }
}
