//! A real rig over UDP: a vision process sends `CameraFrame`s to the
//! bridge, and a motor-driver process takes `MotorCommand`s and answers
//! with `JointReading`s (flatland.proto; one protobuf message per
//! datagram). The sockets are non-blocking: each tick drains what has
//! arrived and never waits. See hw-bridge/README.md for the peers' side.

use std::collections::VecDeque;
use std::io::ErrorKind;
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use flatland_proto::rig::{decode_camera_frame, decode_joint_reading};
use flatland_proto::{JointReading, MotorCommand};
use prost::Message;
use serde::{Deserialize, Serialize};

use crate::rig::{Frame, Joint, Rig, RigFault};

/// Where the peers are.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UdpRigConfig {
    /// The bridge receives camera frames here.
    pub camera_listen: SocketAddr,
    /// The bridge sends commands from, and receives readings on, this.
    pub motor_listen: SocketAddr,
    /// The motor driver's address.
    pub motor_driver: SocketAddr,
    /// No reading for this long is an encoder fault, s.
    pub encoder_timeout: f64,
    /// Told to the driver in every command: brake on your own after this, s.
    pub command_timeout: f64,
}

impl Default for UdpRigConfig {
    fn default() -> Self {
        Self {
            camera_listen: SocketAddr::from(([127, 0, 0, 1], 7600)),
            motor_listen: SocketAddr::from(([127, 0, 0, 1], 7601)),
            motor_driver: SocketAddr::from(([127, 0, 0, 1], 7602)),
            encoder_timeout: 0.02,
            command_timeout: 0.05,
        }
    }
}

/// Counts of what the sockets refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct UdpCounts {
    /// Datagrams that did not decode or validate.
    pub bad: u64,
    /// Frames or readings older than one already used.
    pub stale: u64,
    /// Datagrams from an address that is not the motor driver.
    pub foreign: u64,
    /// Commands the socket would not send.
    pub send_errors: u64,
}

/// The rig behind two UDP sockets.
pub struct UdpRig {
    cfg: UdpRigConfig,
    camera: UdpSocket,
    motor: UdpSocket,
    start: Instant,
    last_frame_sequence: Option<u64>,
    last_joint: Option<(f64, JointReading)>,
    frames: VecDeque<Frame>,
    command_sequence: u64,
    counts: UdpCounts,
    buf: Box<[u8; 2048]>,
}

impl UdpRig {
    /// Bind both sockets.
    pub fn bind(cfg: UdpRigConfig) -> Result<Self, RigFault> {
        let io = |e: std::io::Error| RigFault::Io(e.to_string());
        let camera = UdpSocket::bind(cfg.camera_listen).map_err(io)?;
        let motor = UdpSocket::bind(cfg.motor_listen).map_err(io)?;
        camera.set_nonblocking(true).map_err(io)?;
        motor.set_nonblocking(true).map_err(io)?;
        Ok(Self {
            cfg,
            camera,
            motor,
            start: Instant::now(),
            last_frame_sequence: None,
            last_joint: None,
            frames: VecDeque::new(),
            command_sequence: 0,
            counts: UdpCounts::default(),
            buf: Box::new([0; 2048]),
        })
    }

    /// The addresses bound (useful with port 0).
    pub fn local_addrs(&self) -> (Option<SocketAddr>, Option<SocketAddr>) {
        (self.camera.local_addr().ok(), self.motor.local_addr().ok())
    }

    /// What was refused so far.
    pub fn counts(&self) -> UdpCounts {
        self.counts
    }

    fn drain_camera(&mut self) {
        loop {
            let n = match self.camera.recv_from(&mut self.buf[..]) {
                Ok((n, _)) => n,
                Err(e) if e.kind() == ErrorKind::WouldBlock => return,
                Err(_) => return,
            };
            let now = self.now();
            match decode_camera_frame(&self.buf[..n]) {
                Ok(f) if self.last_frame_sequence.is_none_or(|s| f.sequence > s) => {
                    self.last_frame_sequence = Some(f.sequence);
                    self.frames.push_back(Frame {
                        stamp: now - f.age,
                        x: f.x,
                        y: f.y,
                        phi: f.phi,
                    });
                }
                Ok(_) => self.counts.stale += 1,
                Err(_) => self.counts.bad += 1,
            }
        }
    }

    fn drain_motor(&mut self) {
        loop {
            let (n, from) = match self.motor.recv_from(&mut self.buf[..]) {
                Ok(r) => r,
                Err(_) => return,
            };
            if from != self.cfg.motor_driver {
                self.counts.foreign += 1;
                continue;
            }
            let now = self.now();
            match decode_joint_reading(&self.buf[..n]) {
                Ok(j)
                    if self
                        .last_joint
                        .as_ref()
                        .is_none_or(|(_, l)| j.sequence > l.sequence) =>
                {
                    self.last_joint = Some((now, j));
                }
                Ok(_) => self.counts.stale += 1,
                Err(_) => self.counts.bad += 1,
            }
        }
    }
}

impl Rig for UdpRig {
    fn now(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    fn wait_until(&mut self, t: f64) {
        let target = self.start + Duration::from_secs_f64(t.max(0.0));
        let now = Instant::now();
        if target > now {
            std::thread::sleep(target - now);
        }
    }

    fn joint(&mut self) -> Result<Joint, RigFault> {
        self.drain_motor();
        let now = self.now();
        match &self.last_joint {
            Some((at, j)) if now - at <= self.cfg.encoder_timeout => Ok(Joint {
                theta: j.theta,
                theta_dot: j.theta_dot,
            }),
            Some((at, _)) => Err(RigFault::EncoderSilent {
                ms: (now - at) * 1e3,
            }),
            None => Err(RigFault::EncoderSilent { ms: now * 1e3 }),
        }
    }

    fn next_frame(&mut self) -> Option<Frame> {
        self.drain_camera();
        self.frames.pop_front()
    }

    fn command(&mut self, torque: f64) {
        self.command_sequence += 1;
        let m = MotorCommand {
            sequence: self.command_sequence,
            torque: if torque.is_finite() { torque } else { 0.0 },
            timeout: self.cfg.command_timeout,
        };
        if self
            .motor
            .send_to(&m.encode_to_vec(), self.cfg.motor_driver)
            .is_err()
        {
            self.counts.send_errors += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use flatland_proto::CameraFrame;

    fn loopback() -> SocketAddr {
        SocketAddr::from(([127, 0, 0, 1], 0))
    }

    /// A rig on free ports and its two fake peers.
    fn rig() -> (UdpRig, UdpSocket, UdpSocket) {
        let driver = UdpSocket::bind(loopback()).unwrap();
        driver
            .set_read_timeout(Some(Duration::from_secs(2)))
            .unwrap();
        let cfg = UdpRigConfig {
            camera_listen: loopback(),
            motor_listen: loopback(),
            motor_driver: driver.local_addr().unwrap(),
            ..UdpRigConfig::default()
        };
        let rig = UdpRig::bind(cfg).unwrap();
        let vision = UdpSocket::bind(loopback()).unwrap();
        (rig, vision, driver)
    }

    fn settle(rig: &mut UdpRig) {
        let t = rig.now() + 0.02;
        rig.wait_until(t);
    }

    #[test]
    fn frames_in_order_with_age_and_stale_or_bad_ones_refused() {
        let (mut rig, vision, _driver) = rig();
        let to = rig.local_addrs().0.unwrap();
        let frame = |sequence, x| CameraFrame {
            sequence,
            age: 0.015,
            x,
            y: 40.0,
            phi: 0.5,
        };
        vision.send_to(&frame(2, 10.0).encode_to_vec(), to).unwrap();
        vision.send_to(&frame(1, 11.0).encode_to_vec(), to).unwrap(); // older
        vision.send_to(&[0xff, 0xff, 0xff], to).unwrap(); // garbage
        vision
            .send_to(&frame(3, f64::NAN).encode_to_vec(), to)
            .unwrap(); // NaN
        vision.send_to(&frame(4, 12.0).encode_to_vec(), to).unwrap();
        settle(&mut rig);
        let a = rig.next_frame().unwrap();
        let b = rig.next_frame().unwrap();
        assert!(rig.next_frame().is_none());
        assert_eq!((a.x, b.x), (10.0, 12.0));
        assert!(a.stamp < rig.now() - 0.015 + 1e-9);
        let c = rig.counts();
        assert_eq!((c.stale, c.bad), (1, 2));
    }

    #[test]
    fn commands_reach_the_driver_and_readings_come_back() {
        let (mut rig, vision, driver) = rig();
        assert!(matches!(rig.joint(), Err(RigFault::EncoderSilent { .. })));
        rig.command(1.5);
        let mut buf = [0u8; 256];
        let (n, from) = driver.recv_from(&mut buf).unwrap();
        let cmd = MotorCommand::decode(&buf[..n]).unwrap();
        assert_eq!((cmd.sequence, cmd.torque), (1, 1.5));
        assert!(cmd.timeout > 0.0);
        let reading = JointReading {
            sequence: 7,
            theta: 0.25,
            theta_dot: -0.5,
        };
        driver.send_to(&reading.encode_to_vec(), from).unwrap();
        // A stranger's reading is ignored.
        let fake = JointReading {
            sequence: 8,
            theta: 1.0,
            theta_dot: 0.0,
        };
        vision.send_to(&fake.encode_to_vec(), from).unwrap();
        settle(&mut rig);
        let j = rig.joint().unwrap();
        assert_eq!((j.theta, j.theta_dot), (0.25, -0.5));
        assert_eq!(rig.counts().foreign, 1);
        // Then the driver goes quiet: a fault, not a stale reading.
        let t = rig.now() + 0.05;
        rig.wait_until(t);
        assert!(matches!(rig.joint(), Err(RigFault::EncoderSilent { .. })));
        rig.command(f64::NAN);
        let (n, _) = driver.recv_from(&mut buf).unwrap();
        assert_eq!(MotorCommand::decode(&buf[..n]).unwrap().torque, 0.0);
    }
}
