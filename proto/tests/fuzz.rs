//! Fuzzing the planner's input path: every byte string, every mutation of a
//! good request and every structured request with hostile numbers goes
//! through `decode_request` and `validate_request` (what the server runs
//! on each query), and what validates is planned, without a panic, to a
//! plan of finite numbers or a typed error.
//!
//! The case counts are CI's; `FLATLAND_FUZZ_CASES=N` runs N per property
//! (the note's figures came from a long run of that).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use flatland_core::plan::SystemRequest;
use flatland_core::plan::{MAX_BATS, plan};
use flatland_proto::{self as pb, MAX_PAYLOAD, PlanContext, decode_request, validate_request};
use proptest::prelude::*;
use prost::Message;

fn cases(default: u32) -> u32 {
    std::env::var("FLATLAND_FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

/// A number a hostile or broken client might send.
fn number(lo: f64, hi: f64) -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => lo..hi,
        1 => prop::sample::select(vec![
            f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 0.0, -0.0, 1e300, -1e300,
            f64::MIN_POSITIVE, -f64::MIN_POSITIVE, f64::EPSILON, 1e-300,
        ]),
        1 => any::<f64>(),
    ]
}

fn state() -> impl Strategy<Value = pb::DiskState> {
    (
        number(-80.0, 80.0),
        number(-20.0, 100.0),
        number(-7.0, 7.0),
        number(-50.0, 50.0),
        number(-50.0, 50.0),
        number(-30.0, 30.0),
    )
        .prop_map(|(x, y, phi, xd, yd, phid)| pb::DiskState {
            x,
            y,
            phi,
            xd,
            yd,
            phid,
        })
}

fn opt(s: impl Strategy<Value = f64>) -> impl Strategy<Value = Option<f64>> {
    prop::option::weighted(0.3, s)
}

fn params() -> impl Strategy<Value = Option<pb::ModelParams>> {
    prop::option::weighted(
        0.3,
        (
            opt(number(-200.0, 10.0)),
            opt(number(-1.0, 10.0)),
            opt(number(-1.0, 20.0)),
            opt(number(-1.0, 10.0)),
            opt(number(-0.5, 1.5)),
            opt(number(-0.5, 2.0)),
        )
            .prop_map(
                |(gravity, radius, gyration_sq, batter_offset, restitution, friction)| {
                    pb::ModelParams {
                        gravity,
                        radius,
                        gyration_sq,
                        batter_offset,
                        restitution,
                        friction,
                    }
                },
            ),
    )
}

fn limits() -> impl Strategy<Value = Option<pb::Limits>> {
    prop::option::weighted(
        0.3,
        (
            opt(number(-0.5, 1.0)),
            opt(number(-5.0, 5.0)),
            opt(number(-5.0, 5.0)),
            opt(number(-1.0, 4.0)),
            opt(number(-10.0, 200.0)),
            prop::option::weighted(0.5, table()),
            opt(number(-5.0, 80.0)),
        )
            .prop_map(
                |(
                    min_flight,
                    theta_dot_min,
                    theta_dot_max,
                    max_abs_theta,
                    max_reach,
                    table,
                    table_margin,
                )| pb::Limits {
                    min_flight,
                    theta_dot_min,
                    theta_dot_max,
                    max_abs_theta,
                    max_reach,
                    table,
                    table_margin,
                },
            ),
    )
}

fn table() -> impl Strategy<Value = pb::TableBounds> {
    (
        opt(number(-200.0, 50.0)),
        opt(number(-50.0, 200.0)),
        opt(number(-200.0, 50.0)),
        opt(number(-50.0, 200.0)),
    )
        .prop_map(|(x_min, x_max, y_min, y_max)| pb::TableBounds {
            x_min,
            x_max,
            y_min,
            y_max,
        })
}

fn hopper() -> impl Strategy<Value = Option<pb::HopperProblem>> {
    let stone = (
        opt(number(-50.0, 50.0)),
        opt(number(-50.0, 50.0)),
        number(-10.0, 10.0),
    )
        .prop_map(|(x_left, x_right, top)| pb::Stone {
            x_left,
            x_right,
            top,
        });
    prop::option::weighted(
        0.8,
        (
            prop_oneof![8 => 0u32..8, 1 => any::<u32>()],
            prop::option::weighted(
                0.3,
                (
                    opt(number(-200.0, 10.0)),
                    opt(number(-5.0, 50.0)),
                    opt(number(-5.0, 20.0)),
                    opt(number(-5.0, 5.0)),
                    opt(number(-1.0, 2.0)),
                )
                    .prop_map(
                        |(gravity, gyration_sq, leg_length, hip_offset, friction)| {
                            pb::HopperParams {
                                gravity,
                                gyration_sq,
                                leg_length,
                                hip_offset,
                                friction,
                            }
                        },
                    ),
            ),
            prop::option::weighted(
                0.3,
                (
                    opt(number(-1.0, 2.0)),
                    opt(number(-1.0, 2.0)),
                    opt(number(-1.0, 2.0)),
                    opt(number(-0.5, 0.5)),
                    opt(number(-1.0, 3.0)),
                    opt(number(-1.0, 3.0)),
                )
                    .prop_map(|(a, e0, e1, f, m, w)| pb::HopperLimits {
                        max_abs_alpha: a,
                        min_restitution: e0,
                        max_restitution: e1,
                        min_flight: f,
                        edge_margin: m,
                        swing_clearance: w,
                    }),
            ),
            prop::collection::vec(stone, 0..6),
            prop::collection::vec(prop_oneof![8 => 0u32..6, 1 => any::<u32>()], 0..7),
        )
            .prop_map(
                |(hops, params, limits, terrain, footholds)| pb::HopperProblem {
                    hops,
                    params,
                    limits,
                    terrain,
                    footholds,
                },
            ),
    )
}

prop_compose! {
    fn request()(
        request_id in any::<u64>(),
        stream in prop::option::of("[a-z]{0,8}"),
        bats in prop_oneof![8 => 0u32..5, 1 => any::<u32>()],
        method in prop_oneof![8 => 0i32..3, 1 => any::<i32>()],
        state in state(),
        state_stamp in number(-1e3, 1e3),
        goal in state(),
        weights in prop_oneof![
            3 => Just(vec![]),
            3 => prop::collection::vec(number(0.0, 500.0), 6),
            1 => prop::collection::vec(number(-1.0, 10.0), 0..9),
        ],
        deadline_us in prop_oneof![3 => Just(0u64), 1 => any::<u64>()],
        params in params(),
        limits in limits(),
        // Bounded so the fuzz plans quickly; 0 (unlimited) is the
        // planner's own iteration cap.
        max_evaluations in prop_oneof![1 => Just(0u64), 6 => 1u64..400],
        no_state in prop::bool::weighted(0.05),
        no_goal in prop::bool::weighted(0.05),
        system in prop_oneof![4 => 0i32..2, 3 => Just(2), 1 => any::<i32>()],
        hopper in hopper(),
    ) -> pb::PlanRequest {
        pb::PlanRequest {
            request_id,
            stream_id: stream.unwrap_or_default(),
            bats,
            method,
            state: (!no_state).then_some(state),
            state_stamp,
            goal: (!no_goal).then_some(goal),
            weights,
            deadline_us,
            params,
            limits,
            max_evaluations,
            system,
            hopper,
        }
    }
}

/// What the server does with a payload: decode, validate, plan. Checks
/// what each step promises.
fn serve(bytes: &[u8]) {
    let Ok(r) = decode_request(bytes) else { return };
    let Ok(v) = validate_request(&r) else { return };
    let core = match &v.core {
        SystemRequest::Disk(c) => c,
        SystemRequest::Hopper(h) => return serve_hopper(h, &v),
        _ => return,
    };
    assert!(core.state.to_array().iter().all(|x| x.is_finite()));
    assert!(core.goal.to_array().iter().all(|x| x.is_finite()));
    assert!((1..=MAX_BATS).contains(&core.bats));
    let mut core = core.clone();
    if core.max_evaluations.is_none() {
        core.max_evaluations = Some(400);
    }
    match plan(&core) {
        Ok(p) => {
            assert_eq!(p.controls.len(), 2 * core.bats + 1);
            assert!(p.controls.iter().all(|c| c.is_finite()), "{:?}", p.controls);
            assert!(
                p.objective.is_finite() && p.objective >= 0.0,
                "{}",
                p.objective
            );
            let ctx = PlanContext {
                request_id: v.request_id,
                stream_id: v.stream_id.clone(),
                state_stamp: v.state_stamp,
                solve_us: 1.0,
                planner_id: "fuzz".into(),
                hit_deadline: false,
            };
            let wire = pb::plan_to_wire(&p, &core, &ctx);
            // The reply goes back out through the same decoder.
            let back = pb::decode::<pb::PlanReply>(&pb::plan_reply(wire).encode_to_vec());
            assert!(back.is_ok());
        }
        Err(e) => {
            let _ = pb::error_code(&e);
            assert!(!e.to_string().is_empty());
        }
    }
}

fn good() -> pb::PlanRequest {
    pb::PlanRequest {
        bats: 1,
        stream_id: "s".into(),
        state: Some(pb::DiskState {
            x: 15.0,
            y: 60.0,
            ..Default::default()
        }),
        goal: Some(pb::DiskState {
            x: 35.0,
            y: 35.0,
            ..Default::default()
        }),
        weights: vec![4.0, 4.0, 0.0, 0.5, 0.5, 0.0],
        params: Some(pb::ModelParams {
            friction: Some(0.3),
            ..Default::default()
        }),
        limits: Some(pb::Limits {
            min_flight: Some(0.25),
            ..Default::default()
        }),
        ..Default::default()
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: cases(20_000), ..ProptestConfig::default() })]

    #[test]
    fn any_bytes(bytes in prop::collection::vec(any::<u8>(), 0..1024)) {
        serve(&bytes);
    }

    #[test]
    fn mutated_good_requests(
        edits in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>(), 0u8..3), 1..8),
        cut in any::<prop::sample::Index>(),
        truncate in prop::bool::weighted(0.2),
    ) {
        let mut bytes = good().encode_to_vec();
        for (at, byte, kind) in edits {
            let n = bytes.len();
            let i = at.index(n.max(1)).min(n.saturating_sub(1));
            match kind {
                0 if n > 0 => bytes[i] ^= byte | 1,
                1 => bytes.insert(i, byte),
                _ if n > 0 => { bytes.remove(i); }
                _ => {}
            }
        }
        if truncate && !bytes.is_empty() {
            bytes.truncate(cut.index(bytes.len()));
        }
        serve(&bytes);
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: cases(3_000), ..ProptestConfig::default() })]

    #[test]
    fn structured_requests(r in request()) {
        serve(&r.encode_to_vec());
    }
}

/// The hopper's half of [`serve`].
fn serve_hopper(h: &flatland_core::plan::hop::HopRequest, v: &pb::ValidRequest) {
    assert!(h.state.is_finite() && h.goal.is_finite());
    assert!((1..=flatland_core::hopper::MAX_HOPS).contains(&h.hops));
    let mut h = h.clone();
    if h.max_evaluations.is_none() {
        h.max_evaluations = Some(400);
    }
    match flatland_core::plan::hop::plan_hops(&h) {
        Ok(p) => {
            assert_eq!(p.controls.len(), 2 * h.hops);
            assert!(p.controls.iter().all(|c| c.is_finite()), "{:?}", p.controls);
            assert!(p.objective.is_finite() && p.objective >= 0.0);
            let ctx = PlanContext {
                request_id: v.request_id,
                ..Default::default()
            };
            let wire = pb::hop_plan_to_wire(&p, &h, &ctx);
            assert!(pb::decode::<pb::PlanReply>(&pb::plan_reply(wire).encode_to_vec()).is_ok());
        }
        Err(e) => {
            let _ = pb::error_code(&e);
            assert!(!e.to_string().is_empty());
        }
    }
}

#[test]
fn the_good_request_plans() {
    let v = validate_request(&decode_request(&good().encode_to_vec()).unwrap()).unwrap();
    let SystemRequest::Disk(core) = &v.core else {
        panic!("a request without a system is the disk's")
    };
    assert!(plan(core).unwrap().feasible);
}

#[test]
fn oversized_payloads_are_refused_unread() {
    // A valid request padded past the limit with an unknown field.
    let mut bytes = good().encode_to_vec();
    let pad = MAX_PAYLOAD;
    // Field 1000, wire type 2 (length-delimited).
    prost::encoding::encode_key(1000, prost::encoding::WireType::LengthDelimited, &mut bytes);
    prost::encoding::encode_varint(pad as u64, &mut bytes);
    bytes.resize(bytes.len() + pad, 0);
    let e = decode_request(&bytes).unwrap_err();
    assert!(e.message.contains("exceeds"), "{}", e.message);
    // Just under the limit, the same unknown field is skipped.
    let mut ok = good().encode_to_vec();
    prost::encoding::encode_key(1000, prost::encoding::WireType::LengthDelimited, &mut ok);
    prost::encoding::encode_varint(100, &mut ok);
    ok.resize(ok.len() + 100, 0);
    assert!(decode_request(&ok).is_ok());
}
