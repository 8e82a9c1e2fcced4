//! The data behind each figure, checked against the paper's claims (not
//! pixels), and the files written.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use flatland_core::Weights;
use flatland_core::plan::Method;
use flatland_figures::data::{self, CONTOUR_START, CONTOUR_THETA_DOT, GOAL};

fn g_at(w: &Weights, t1: f64, t2: f64) -> f64 {
    data::one_bat_objective(
        w,
        &flatland_core::DiskState::from_array(CONTOUR_START),
        [t1, CONTOUR_THETA_DOT, t2],
    )
}

#[test]
fn contour_minimum_is_the_lowest_point_and_a_local_minimum() {
    for w in [Weights::ONE_BAT, Weights::THREE_BAT] {
        let m = data::objective_map(w, 60);
        let (t1, t2, g) = m.min;
        let lowest =
            m.g.iter()
                .flatten()
                .filter(|v| v.is_finite())
                .fold(f64::INFINITY, |a, b| a.min(*b));
        assert!(g <= lowest, "refined {g} above the grid's {lowest}");
        for (d1, d2) in [(1e-3, 0.0), (-1e-3, 0.0), (0.0, 1e-3), (0.0, -1e-3)] {
            assert!(
                g_at(&w, t1 + d1, t2 + d2) >= g - 1e-9,
                "not a local minimum at ({t1}, {t2})"
            );
        }
        assert!((g - g_at(&w, t1, t2)).abs() < 1e-9);
    }
    // The angular weights move the minimum (Figures 5 and 6 differ).
    let (a, b) = (
        data::objective_map(Weights::ONE_BAT, 60).min,
        data::objective_map(Weights::THREE_BAT, 60).min,
    );
    assert!((a.1 - b.1).abs() > 0.1, "{a:?} vs {b:?}");
}

#[test]
fn figure_6_has_the_mod_2pi_ridges() {
    // phi is compared mod 2 pi: where the final phi passes goal + pi the
    // orientation term folds, and g has a ridge (a local maximum along
    // t2). Without the angular weights (Figure 5) there are none.
    let ridges = |w: &Weights| {
        let mut n = 0;
        for t1 in [1.3, 1.5, 1.7, 1.9] {
            let g: Vec<f64> = (0..600)
                .map(|k| g_at(w, t1, 0.2 + 1.8 * k as f64 / 600.0))
                .collect();
            n += g.windows(3).filter(|v| v[1] > v[0] && v[1] > v[2]).count();
        }
        n
    };
    let (five, six) = (ridges(&Weights::ONE_BAT), ridges(&Weights::THREE_BAT));
    assert!(
        six >= 4 && six > five,
        "ridges: figure 5 {five}, figure 6 {six}"
    );
}

#[test]
fn figure_7_converges_to_the_apex() {
    let (r, path) = data::juggle_figure(20);
    assert_eq!(r.apexes.len(), 20);
    let last = r.apexes.last().unwrap();
    assert!(last.position_error < 0.01, "{}", last.position_error);
    assert!(
        r.converged_at.is_some_and(|k| k <= 15),
        "{:?}",
        r.converged_at
    );
    assert_eq!(path.bats.len(), 20);
    let z0 = path.z[0];
    assert!((z0.x - 15.0).abs() < 1e-12 && (z0.y - 60.0).abs() < 1e-12);
    // The path is continuous: no jumps between samples.
    for w in path.z.windows(2) {
        assert!((w[1].x - w[0].x).hypot(w[1].y - w[0].y) < 2.0);
    }
}

#[test]
fn figure_8_counts_and_the_empty_small_x_columns() {
    let fast = data::doa_figure(Method::Fast, 25);
    let paper = data::doa_figure(Method::Paper, 25);
    assert_eq!(fast.len(), 156);
    assert_eq!(
        fast.iter().filter(|p| p.converged_at.is_some()).count(),
        156
    );
    assert_eq!(
        paper.iter().filter(|p| p.converged_at.is_some()).count(),
        119
    );
    // The paper: "the empty region to the left (small x values)".
    assert!(
        paper
            .iter()
            .filter(|p| p.x <= 10.0)
            .all(|p| p.converged_at.is_none())
    );
    assert!(
        paper
            .iter()
            .filter(|p| p.converged_at.is_none())
            .all(|p| p.reason.is_some())
    );
}

#[test]
fn figures_9_to_11_are_the_papers_three_bat() {
    let (p, path) = data::three_bat_figure().unwrap();
    assert!(p.exact && p.feasible);
    let table = [(1.189, -0.05764), (3.710, 0.11841), (4.988, -0.10128)];
    for (imp, (t, th)) in p.impacts.iter().zip(table) {
        assert!((imp.time - t).abs() < 2e-3, "{} vs {t}", imp.time);
        assert!((imp.theta() - th).abs() < 2e-3, "{} vs {th}", imp.theta());
    }
    let end = path.z.last().unwrap().to_array();
    for i in [0, 1, 3, 4, 5] {
        assert!((end[i] - GOAL[i]).abs() < 1e-3, "{i}: {end:?}");
    }
    assert!(flatland_core::wrap_angle(end[2] - GOAL[2]).abs() < 1e-3);
}

#[test]
fn every_figure_is_written_as_png_and_svg() {
    let dir = std::env::temp_dir().join(format!("flatland-figures-{}", std::process::id()));
    let fig5 = data::objective_map(Weights::ONE_BAT, 30);
    let fig6 = data::objective_map(Weights::THREE_BAT, 30);
    let juggle = data::juggle_figure(5);
    let fast = data::doa_figure(Method::Fast, 3);
    let three = data::three_bat_figure().unwrap();
    let files =
        flatland_figures::write_all(&dir, &fig5, &fig6, &juggle, &fast, &fast, &three).unwrap();
    assert_eq!(files.len(), 14);
    for f in &files {
        let bytes = std::fs::read(f).unwrap();
        if f.extension().unwrap() == "png" {
            assert_eq!(&bytes[1..4], b"PNG", "{}", f.display());
        } else {
            let text = String::from_utf8(bytes).unwrap();
            assert!(
                text.contains("<svg") && text.contains("<text"),
                "{}",
                f.display()
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn records_parse_plot_and_refuse_bad_lines() {
    use flatland_figures::record::{self, Line};
    let text = r#"
{"kind":"goal","t":0.0,"mode":"juggle","goal":[35.0,35.0,0.0,0.0,0.0,0.0]}
{"kind":"truth","t":0.0,"disk":[15.0,60.0,0.0,0.0,0.0,0.0],"theta":0.0}
{"kind":"status","t":0.5,"batter":"tracking","theta":0.01,"theta_desired":0.012,"torque":0.3,"faults":[]}
{"kind":"plan","t":0.4,"estimate":3,"bats":[[1.1,-0.1,0.3]],"objective":0.5}
{"kind":"bat","t":1.1,"theta":-0.1,"theta_dot":0.3,"pre":[15.0,4.0,0.0,0.0,-90.0,0.0],"post":[15.0,4.0,0.0,10.0,60.0,0.0]}
{"kind":"apex","t":1.8,"state":[32.0,39.0,0.0,10.0,0.0,0.0]}
{"kind":"truth","t":1.8,"disk":null,"theta":0.0}
"#;
    let lines = record::parse(text).unwrap();
    assert_eq!(lines.len(), 7);
    assert!(matches!(lines[5], Line::Apex { .. }));
    let d = record::apex_distances(&lines);
    assert_eq!(d.len(), 1);
    assert!((d[0].1 - 5.0).abs() < 1e-12 && d[0].2 == "juggle");
    let dir = std::env::temp_dir().join(format!("flatland-record-{}", std::process::id()));
    assert_eq!(record::plot(&lines, &dir).unwrap().len(), 6);
    let _ = std::fs::remove_dir_all(&dir);
    let bad = record::parse("{\"kind\":\"goal\",\"t\":0}\n").unwrap_err();
    assert_eq!(bad.line, 1);
    assert!(record::parse("not json").is_err());
    assert!(record::parse("{\"kind\":\"teleport\",\"t\":1}").is_err());
}

/// The hopper figure's leg is the model's: drawn from each hop's pre-touchdown
/// body at its angle, it ends at the model's foot on the stone's top (a hip
/// offset and a spinning body, so every term counts). Its foot errors pair
/// each aim with its own touchdown and leave out an aim at another stone.
#[test]
fn hopper_figure_draws_the_models_leg_and_pairs_aims_with_touchdowns() {
    use flatland_core::hopper::{BodyState, HopperParamsSpec, Stone, Terrain, simulate_hops};
    use flatland_figures::hopper::{self, HopperRun, RunAim, RunTouchdown};
    let params = HopperParamsSpec {
        hip_offset: 2.0,
        ..HopperParamsSpec::default()
    }
    .validate()
    .unwrap();
    let stones = vec![
        Stone {
            x_left: -10.0,
            x_right: 6.0,
            top: 0.0,
        },
        Stone {
            x_left: 9.0,
            x_right: 30.0,
            top: 2.5,
        },
    ];
    let terrain = Terrain::new(stones.clone()).unwrap();
    let z0 = BodyState::from_array([0.0, 25.0, 0.05, 6.0, 0.0, 0.3]);
    let traj = simulate_hops(&params, &terrain, &z0, &[-0.02, 0.9, -0.02, 0.9, 0.0, 0.9]).unwrap();
    let touchdowns: Vec<RunTouchdown> = traj
        .hops
        .iter()
        .map(|h| RunTouchdown {
            body: h.pre,
            alpha: h.alpha,
            stone: h.stone,
            foot_x: h.foot_x,
            on_stone: true,
        })
        .collect();
    let run = HopperRun {
        title: "test".into(),
        stones: stones.clone(),
        leg_length: params.leg_length(),
        hip_offset: params.hip_offset(),
        body_radius: 3.0,
        path: vec![(0.0, 25.0), (20.0, 20.0)],
        touchdowns: touchdowns.clone(),
        aims: vec![
            RunAim {
                hop: 0,
                stone: traj.hops[0].stone,
                foot_x: traj.hops[0].foot_x - 0.25,
                from_plan: true,
            },
            RunAim {
                hop: 1,
                stone: 99,
                foot_x: 0.0,
                from_plan: true,
            },
            RunAim {
                hop: 2,
                stone: traj.hops[2].stone,
                foot_x: traj.hops[2].foot_x + 0.5,
                from_plan: false,
            },
            RunAim {
                hop: 7,
                stone: 0,
                foot_x: 0.0,
                from_plan: false,
            },
        ],
        fall: None,
    };
    assert!(
        traj.hops.iter().any(|h| h.stone == 1),
        "a hop lands on the raised stone"
    );
    for (t, h) in touchdowns.iter().zip(&traj.hops) {
        let (hip, foot) = run.leg(&t.body, t.alpha);
        assert!((foot.0 - h.foot_x).abs() < 1e-9, "{foot:?} vs {}", h.foot_x);
        assert!((foot.1 - stones[h.stone].top).abs() < 1e-6, "{foot:?}");
        let l = ((foot.0 - hip.0).powi(2) + (foot.1 - hip.1).powi(2)).sqrt();
        assert!((l - 10.0).abs() < 1e-9);
    }
    let errs = run.foot_errors();
    assert_eq!(errs.len(), 2, "{errs:?}");
    assert!((errs[0].1 - 0.25).abs() < 1e-12 && errs[0].0 == 0 && errs[0].2);
    assert!((errs[1].1 + 0.5).abs() < 1e-12 && errs[1].0 == 2 && !errs[1].2);
    // The extent holds every stone and leg; one scale on both axes.
    let (x, y) = run.extent();
    assert!(
        x.start < -10.0 && x.end > 30.0 && y.start < 0.0 && y.end > 25.0,
        "{x:?} {y:?}"
    );
    let (w, h) = hopper::size(&run, 1500);
    assert!(w <= 1500 && h > 240);
    let dir = std::env::temp_dir().join(format!("flatland-hopper-fig-{}", std::process::id()));
    let files = hopper::write(&dir, "hopper", &run).unwrap();
    assert_eq!(files.len(), 2);
    let svg = std::fs::read_to_string(&files[1]).unwrap();
    assert!(svg.contains("flown foothold") && svg.contains("planned foothold"));
    assert!(
        svg.contains("fallback"),
        "the fallback's aim is in the legend"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
