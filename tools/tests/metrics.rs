//! Hand-computed cases of the Argoverse metrics and the constant-velocity baseline (`tpcn_tools::metrics`).

use tpcn_tools::dataset::{Instance, Kind, Point};
use tpcn_tools::metrics::{
    at_k, constant_velocity, ground_truth, scene_metrics, Accumulator, MetricsError, ModeError, MISS_THRESHOLD,
};

fn pt(x: f64, y: f64, frame: i32) -> Point {
    Point { x, y, frame }
}

/// A target at `(x0 + vx * t, y0)` for t = 0..19, future given per frame by `fut(t)`.
fn target(fut: impl Fn(i32) -> (f64, f64)) -> Instance {
    Instance {
        kind: Kind::Target,
        track: 1,
        points: (0..20).map(|t| pt(10.0 + t as f64, -3.0, t)).collect(),
        future: (20..50)
            .map(|t| {
                let (x, y) = fut(t);
                pt(x, y, t)
            })
            .collect(),
    }
}

/// A mode: one point per future frame.
fn mode(f: impl Fn(i32) -> (f64, f64)) -> Vec<[f64; 2]> {
    (20..50)
        .map(|t| {
            let (x, y) = f(t);
            [x, y]
        })
        .collect()
}

#[test]
fn straight_line_exact_forecast_has_zero_error_and_offset_forecast_its_offset() {
    let tgt = target(|t| (10.0 + t as f64, -3.0));
    let exact = mode(|t| (10.0 + t as f64, -3.0));
    // 3-4-5 offset: every frame off by exactly 5 m.
    let off = mode(|t| (13.0 + t as f64, 1.0));
    let m = scene_metrics(std::slice::from_ref(&exact), &tgt).unwrap();
    assert_eq!(m.modes[0], ModeError { ade: 0.0, fde: 0.0 });
    let m = scene_metrics(&[off, exact], &tgt).unwrap();
    assert_eq!(m.modes[0], ModeError { ade: 5.0, fde: 5.0 });
    // K = 1 sees only the best-ranked (offset) mode; K = 6 finds the exact one.
    assert_eq!((m.at[0].mode, m.at[0].min_fde, m.at[0].min_ade, m.at[0].miss), (0, 5.0, 5.0, true));
    assert_eq!((m.at[1].mode, m.at[1].min_fde, m.at[1].min_ade, m.at[1].miss), (1, 0.0, 0.0, false));
}

#[test]
fn min_ade_is_the_ade_of_the_min_fde_mode_not_the_smallest_ade() {
    let tgt = target(|t| (10.0 + t as f64, -3.0));
    // Mode A: 1 m to the left at every frame: ADE 1, FDE 1.
    let a = mode(|t| (10.0 + t as f64, -2.0));
    // Mode B: error grows linearly, (t - 19) * 0.1 m: errors 0.1 .. 3.0, ADE = 0.1 * 15.5 = 1.55, FDE = 3.0.
    let b = mode(|t| (10.0 + t as f64, -3.0 + 0.1 * (t - 19) as f64));
    // Mode C: 4 m off for frames 20..48, exact at 49: ADE = 4 * 29 / 30, FDE = 0.
    let c = mode(|t| (10.0 + t as f64, if t == 49 { -3.0 } else { 1.0 }));
    let m = scene_metrics(&[b, a, c], &tgt).unwrap();
    assert!((m.modes[0].ade - 1.55).abs() < 1e-12 && (m.modes[0].fde - 3.0).abs() < 1e-12, "{:?}", m.modes[0]);
    assert_eq!(m.modes[1], ModeError { ade: 1.0, fde: 1.0 });
    assert!((m.modes[2].ade - 116.0 / 30.0).abs() < 1e-12 && m.modes[2].fde == 0.0, "{:?}", m.modes[2]);
    // K = 6: min FDE is mode C (0 m); its ADE 3.8667 is reported although mode A has ADE 1.
    assert_eq!(m.at[1].mode, 2);
    assert_eq!(m.at[1].min_fde, 0.0);
    assert!((m.at[1].min_ade - 116.0 / 30.0).abs() < 1e-12);
    assert!(!m.at[1].miss);
    // K = 1: mode B only.
    assert_eq!(m.at[0].mode, 0);
    assert!((m.at[0].min_ade - 1.55).abs() < 1e-12);
    assert!(m.at[0].miss, "FDE 3.0 > 2.0");
}

#[test]
fn miss_needs_strictly_more_than_two_metres() {
    assert_eq!(MISS_THRESHOLD, 2.0);
    let tgt = target(|t| (10.0 + t as f64, -3.0));
    // Endpoint exactly 2 m off (0, 2): representable, so FDE is exactly 2.0.
    let at_two = mode(|t| (10.0 + t as f64, if t == 49 { -1.0 } else { -3.0 }));
    let m = scene_metrics(&[at_two], &tgt).unwrap();
    assert_eq!(m.at[0].min_fde, 2.0);
    assert!(!m.at[0].miss && !m.at[1].miss);
    let beyond = mode(|t| (10.0 + t as f64, if t == 49 { -1.0 + 1e-9 } else { -3.0 }));
    let m = scene_metrics(&[beyond], &tgt).unwrap();
    assert!(m.at[0].miss && m.at[1].miss);
}

#[test]
fn k6_uses_only_the_first_six_modes_and_ties_keep_the_better_rank() {
    let tgt = target(|t| (10.0 + t as f64, -3.0));
    let off = |d: f64| mode(move |t| (10.0 + t as f64, -3.0 + d));
    // Ranks 0..5 are 6, 5, 4, 3, 3, 3 m off; rank 6 is exact but outside K = 6.
    let modes = vec![off(6.0), off(5.0), off(4.0), off(3.0), off(-3.0), off(3.0), off(0.0)];
    let m = scene_metrics(&modes, &tgt).unwrap();
    assert_eq!((m.at[0].mode, m.at[0].min_fde), (0, 6.0));
    assert_eq!((m.at[1].mode, m.at[1].min_fde, m.at[1].min_ade), (3, 3.0, 3.0));
    // Fewer modes than K: K = 6 takes what there is.
    let e = [ModeError { ade: 2.0, fde: 4.0 }, ModeError { ade: 3.0, fde: 1.0 }];
    let a = at_k(&e, 6).unwrap();
    assert_eq!((a.mode, a.min_ade, a.min_fde), (1, 3.0, 1.0));
}

#[test]
fn accumulator_means_over_scenes() {
    let tgt = target(|t| (10.0 + t as f64, -3.0));
    let off = |d: f64| mode(move |t| (10.0 + t as f64, -3.0 + d));
    let mut acc = Accumulator::default();
    assert!(acc.finish().is_none());
    // Scene 1: ranks 3 m, 1 m off. Scene 2: 0.5 m, 4 m off.
    acc.add(&scene_metrics(&[off(3.0), off(1.0)], &tgt).unwrap());
    acc.add(&scene_metrics(&[off(0.5), off(4.0)], &tgt).unwrap());
    let r = acc.finish().unwrap();
    assert_eq!(r.scenes, 2);
    assert_eq!((r.min_ade1, r.min_fde1, r.mr1), (1.75, 1.75, 0.5));
    assert_eq!((r.min_ade6, r.min_fde6, r.mr6), (0.75, 0.75, 0.0));
    let json = serde_json::to_value(r).unwrap();
    for k in ["scenes", "minADE1", "minFDE1", "MR1", "minADE6", "minFDE6", "MR6"] {
        assert!(json.get(k).is_some(), "key {k} in {json}");
    }
}

#[test]
fn ground_truth_is_matched_by_frame_and_must_be_complete() {
    let mut tgt = target(|t| (t as f64, 0.0));
    assert_eq!(ground_truth(&tgt).unwrap()[29], [49.0, 0.0]);
    tgt.future.remove(15); // frame 35
    assert_eq!(ground_truth(&tgt), Err(MetricsError::MissingFuture { have: 29, missing: 35 }));
    let e = scene_metrics(&[mode(|t| (t as f64, 0.0))], &tgt).unwrap_err();
    assert_eq!(e.to_string(), "target has 29 of 30 future frames (frame 35 missing)");
}

#[test]
fn bad_modes_are_errors_naming_the_mode() {
    let tgt = target(|t| (t as f64, 0.0));
    let mut short = mode(|t| (t as f64, 0.0));
    short.pop();
    let e = scene_metrics(&[mode(|t| (t as f64, 0.0)), short], &tgt).unwrap_err();
    assert_eq!(e.to_string(), "mode 1 has 29 points, expected 30");
    let mut nan = mode(|t| (t as f64, 0.0));
    nan[4][1] = f64::NAN;
    let e = scene_metrics(&[nan], &tgt).unwrap_err();
    assert_eq!(e.to_string(), "mode 0, future frame 24: non-finite prediction (24, NaN)");
    let none: [Vec<[f64; 2]>; 0] = [];
    assert_eq!(scene_metrics(&none, &tgt).unwrap_err(), MetricsError::NoMode);
}

#[test]
fn constant_velocity_uses_mean_of_last_five_steps() {
    // Accelerating target: x = t^2 / 2. Frames 14 and 19: x = 98 and 180.5, v = 82.5 / 5 = 16.5 m/frame.
    let pts: Vec<Point> = (0..20).map(|t| pt((t * t) as f64 / 2.0, 7.0 - t as f64, t)).collect();
    let f = constant_velocity(&pts).unwrap();
    assert_eq!(f.len(), 30);
    assert_eq!(f[0], [180.5 + 16.5, 7.0 - 19.0 - 1.0]);
    assert_eq!(f[29], [180.5 + 16.5 * 30.0, 7.0 - 19.0 - 30.0]);
}

#[test]
fn constant_velocity_with_frame_14_missing_uses_the_earliest_frame_after_it() {
    // Frames 0..13 move fast (ignored), then frames 16, 18, 19 at y = 0, 3, 4.5: q = frame 16, v = 4.5 / 3 = 1.5.
    let mut pts: Vec<Point> = (0..14).map(|t| pt(100.0 * t as f64, 0.0, t)).collect();
    pts.extend([pt(5.0, 0.0, 16), pt(5.0, 3.0, 18), pt(5.0, 4.5, 19)]);
    let f = constant_velocity(&pts).unwrap();
    assert_eq!(f[0], [5.0, 6.0]);
    assert_eq!(f[10], [5.0, 4.5 + 1.5 * 11.0]);
    // Only frame 19 in the window: standing still.
    let pts = vec![pt(0.0, 0.0, 3), pt(-2.0, 8.0, 19)];
    assert!(constant_velocity(&pts).unwrap().iter().all(|p| *p == [-2.0, 8.0]));
    assert_eq!(constant_velocity(&[]), Err(MetricsError::NoHistory));
}
