//! The bridge's estimator against the simulated rig: the filter tracks a
//! disk in flight through the camera's noise and latency, and predicts a
//! bat from the encoder through a blackout.

#![allow(clippy::unwrap_used)]

use flatland_bridge::{Estimator, EstimatorConfig, Rig};
use flatland_core::DiskState;
use flatland_sim::{SimConfig, SimRig};

/// Run the estimator on the simulator with a still batter.
fn track(cfg: SimConfig, until: f64) -> (Estimator, SimRig) {
    let mut rig = SimRig::new(cfg).unwrap();
    let mut est = Estimator::new(EstimatorConfig::default(), *rig.params());
    let mut t = 0.0;
    while t < until {
        t += 0.001;
        rig.wait_until(t);
        let j = rig.joint().unwrap();
        est.predict(t, j);
        while let Some(f) = rig.next_frame() {
            est.measure(&f);
        }
    }
    (est, rig)
}

fn err(a: &DiskState, b: &DiskState) -> [f64; 6] {
    let (a, b) = (a.to_array(), b.to_array());
    core::array::from_fn(|i| (a[i] - b[i]).abs())
}

#[test]
fn converges_in_flight_with_noise_and_latency() {
    let cfg = SimConfig {
        speed: 0.0,
        initial: [40.0, 60.0, 0.0, 5.0, 20.0, 10.0],
        ..SimConfig::default()
    };
    let (est, rig) = track(cfg, 0.8);
    let truth = rig.log().lock().unwrap().disk.unwrap();
    let e = err(&est.state().unwrap(), &truth);
    assert!(e[0] < 0.2 && e[1] < 0.2, "{e:?}");
    assert!(e[3] < 1.0 && e[4] < 1.0, "{e:?}");
    assert!(e[2] < 0.05 && e[5] < 0.3, "{e:?}");
}

#[test]
fn predicts_a_bat_and_through_a_blackout() {
    // A drop onto the still batter at x = 30; the camera goes dark
    // from before the bounce until well after it.
    let mut cfg = SimConfig {
        speed: 0.0,
        initial: [30.0, 30.0, 0.0, 0.0, 0.0, 1.0],
        ..SimConfig::default()
    };
    let t_hit = ((30.0f64 - 6.0) * 2.0 / 85.5).sqrt();
    cfg.camera.blackouts = vec![[t_hit - 0.1, t_hit + 0.2]];
    let (est, rig) = track(cfg, t_hit + 0.2);
    assert_eq!(est.bats(), 1);
    let truth = rig.log().lock().unwrap().disk.unwrap();
    let e = err(&est.state().unwrap(), &truth);
    assert!(
        e[1] < 0.5 && e[4] < 2.0,
        "no frames for 0.3 s across a bat: {e:?}"
    );
}
