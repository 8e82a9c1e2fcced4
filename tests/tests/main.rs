//! Whole-system integration tests, one binary: planners, clients and
//! simulated bridges in this process, over real zenoh sessions.
//!
//! Every session listens or connects on 127.0.0.1 only, multicast scouting
//! is off, each test takes its own free ports, and every await is under a
//! timeout, so a hung test fails instead of hanging CI.

// Helpers here panic on the unexpected: that is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

#[macro_use]
mod common;
mod closed_loop;
mod hopper;
mod rally;
mod rig;
mod service;
#[allow(dead_code)] // the fault tests use the rest
mod sim_bridge;
