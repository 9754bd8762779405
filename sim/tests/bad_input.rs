//! Bad input is counted and skipped with a clear message, never a panic, and never
//! loses state already accepted.

use nalgebra::{Isometry3, Vector3};
use sitetrack_perception::{BoundingBox, Frame, FrameError, Label, Pipeline, PipelineConfig, TrackReport};
use sitetrack_sim::{SimConfig, SimFrame, Simulator};

/// A pipeline that has tracked the simulated workers for a while.
fn warmed_up() -> (Pipeline, Vec<SimFrame>) {
    let config = PipelineConfig::default();
    let mut p = Pipeline::new(config.clone()).expect("valid");
    let frames: Vec<_> = Simulator::new(SimConfig { duration_secs: 12.0, seed: 5, ..SimConfig::default() }, &config.camera).collect();
    for f in &frames {
        p.process(&f.frame()).expect("simulated frames are valid");
    }
    (p, frames)
}

#[test]
fn nan_and_inf_points_are_counted_and_skipped() {
    let (mut p, frames) = warmed_up();
    let last = frames.last().expect("frames");
    let mut points = last.points_in_map.clone();
    points.extend([[f32::NAN, 1.0, 1.0], [1.0, f32::INFINITY, 1.0], [1.0, 1.0, f32::NEG_INFINITY]]);
    let before = p.counters().points_non_finite;
    let out = p.process(&Frame {
        stamp_ns: last.stamp_ns + 100_000_000,
        map_from_lidar: &last.map_from_lidar,
        points_in_map: &points,
        boxes: None,
    });
    assert!(out.is_ok());
    assert_eq!(p.counters().points_non_finite, before + 3);
}

#[test]
fn an_empty_scan_is_rejected_and_keeps_the_tracks() {
    let (mut p, frames) = warmed_up();
    let last = frames.last().expect("frames");
    let tracks_before = p
        .process(&Frame {
            stamp_ns: last.stamp_ns + 100_000_000,
            map_from_lidar: &last.map_from_lidar,
            points_in_map: &last.points_in_map,
            boxes: None,
        })
        .expect("ok")
        .tracks;
    assert!(!tracks_before.is_empty());
    let err = p
        .process(&Frame { stamp_ns: last.stamp_ns + 200_000_000, map_from_lidar: &last.map_from_lidar, points_in_map: &[], boxes: None })
        .unwrap_err();
    assert!(matches!(err, FrameError::EmptyScan { total: 0, .. }), "{err}");
    assert!(err.to_string().contains("no usable point"));
    // All-NaN is as empty as no points at all.
    let nan = vec![[f32::NAN; 3]; 50];
    let err = p
        .process(&Frame { stamp_ns: last.stamp_ns + 300_000_000, map_from_lidar: &last.map_from_lidar, points_in_map: &nan, boxes: None })
        .unwrap_err();
    assert!(matches!(err, FrameError::EmptyScan { total: 50, non_finite: 50, .. }), "{err}");
    assert_eq!(p.counters().frames_rejected_empty, 2);
    // The next good frame continues the same tracks.
    let after = p
        .process(&Frame {
            stamp_ns: last.stamp_ns + 400_000_000,
            map_from_lidar: &last.map_from_lidar,
            points_in_map: &last.points_in_map,
            boxes: None,
        })
        .expect("ok")
        .tracks;
    let ids = |t: &[TrackReport]| t.iter().map(|r| r.id).collect::<Vec<_>>();
    assert!(ids(&after).iter().any(|id| ids(&tracks_before).contains(id)));
}

#[test]
fn points_outside_the_grid_are_counted() {
    let mut p = Pipeline::new(PipelineConfig::default()).expect("valid");
    let pose = Isometry3::translation(5.0, 5.0, 0.45);
    let points = [[-50.0f32, 5.0, 1.0], [5.0, 500.0, 1.0], [6.0, 6.0, 1.0]];
    p.process(&Frame { stamp_ns: 1, map_from_lidar: &pose, points_in_map: &points, boxes: None }).expect("one point is inside");
    assert_eq!(p.counters().points_out_of_grid, 2);
    assert_eq!(p.counters().points_used, 1);
    let err = p.process(&Frame { stamp_ns: 2, map_from_lidar: &pose, points_in_map: &points[..2], boxes: None }).unwrap_err();
    assert!(matches!(err, FrameError::EmptyScan { out_of_grid: 2, .. }), "{err}");
}

#[test]
fn a_stamp_going_backwards_is_rejected_without_touching_state() {
    let (mut p, frames) = warmed_up();
    let last = frames.last().expect("frames");
    let counters = *p.counters();
    let frames_in_grid = p.grid().frames();
    let older = &frames[frames.len() - 5];
    let err = p
        .process(&Frame {
            stamp_ns: older.stamp_ns,
            map_from_lidar: &older.map_from_lidar,
            points_in_map: &older.points_in_map,
            boxes: None,
        })
        .unwrap_err();
    assert_eq!(err, FrameError::StampNotIncreasing { previous_ns: last.stamp_ns, stamp_ns: older.stamp_ns });
    assert!(err.to_string().contains("does not come after"));
    let same = p.process(&Frame {
        stamp_ns: last.stamp_ns,
        map_from_lidar: &last.map_from_lidar,
        points_in_map: &last.points_in_map,
        boxes: None,
    });
    assert!(same.is_err());
    assert_eq!(p.grid().frames(), frames_in_grid);
    assert_eq!(p.counters().frames_rejected_stamp, counters.frames_rejected_stamp + 2);
    assert_eq!(p.counters().frames_processed, counters.frames_processed);
}

#[test]
fn inverted_and_non_finite_boxes_are_counted_and_skipped() {
    let (mut p, frames) = warmed_up();
    let last = frames.last().expect("frames");
    let mut boxes = last.boxes.clone();
    boxes.push(BoundingBox { u_min: 900.0, u_max: 800.0, label: Label::Person, score: 0.9, rows: None });
    boxes.push(BoundingBox { u_min: f64::NAN, u_max: 800.0, label: Label::Person, score: 0.9, rows: None });
    boxes.push(BoundingBox { u_min: 100.0, u_max: 120.0, label: Label::Person, score: f32::NAN, rows: None });
    let before = p.counters().boxes_invalid;
    let out = p.process(&Frame {
        stamp_ns: last.stamp_ns + 100_000_000,
        map_from_lidar: &last.map_from_lidar,
        points_in_map: &last.points_in_map,
        boxes: Some(&boxes),
    });
    assert!(out.is_ok());
    assert_eq!(p.counters().boxes_invalid, before + 3);
}

#[test]
fn a_non_finite_pose_is_rejected() {
    let mut p = Pipeline::new(PipelineConfig::default()).expect("valid");
    let pose = Isometry3::new(Vector3::new(f64::NAN, 0.0, 0.0), Vector3::zeros());
    let err = p.process(&Frame { stamp_ns: 1, map_from_lidar: &pose, points_in_map: &[[1.0, 1.0, 1.0]], boxes: None }).unwrap_err();
    assert_eq!(err, FrameError::NonFinitePose);
    // The rejected frame did not set the stamp: an earlier good stamp still works.
    let good = Isometry3::translation(1.0, 1.0, 0.4);
    assert!(p.process(&Frame { stamp_ns: 0, map_from_lidar: &good, points_in_map: &[[2.0, 2.0, 1.0]], boxes: None }).is_ok());
}

#[test]
fn an_invalid_configuration_is_an_error_not_a_panic() {
    let mut config = PipelineConfig::default();
    config.grid.resolution_m = 0.0;
    assert!(Pipeline::new(config).is_err());
}
