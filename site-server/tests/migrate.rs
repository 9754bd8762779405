//! `site-server migrate --from sqlite:PATH --to postgres:URL --site ID`: a SQLite store
//! with every kind of row, copied by the real command into a PostgreSQL site, reads back
//! the same through the `Store` trait; a second copy into the same site is refused.

// Setup failures in tests and their helpers panic with the error.
#![allow(clippy::unwrap_used)]

mod common;

use common::*;
use nalgebra::{Matrix2, Vector2};
use site_server::auth::{Scope, TokenRecord};
use site_server::plan::{PlanImageRecord, PlanRecord};
use site_server::{
    ActionKind, Alert, AlertAction, AlertQuery, FrameRecord, HistoryQuery, MuteRecord, ObservationRecord, Record, SiteTrack, SqliteStore,
    Store, ZoneRecord,
};
use sitetrack_proto::{Id, Label, MotionState, SafetyLevel, SafetyReason};
use sitetrack_site::records::{MergeRecord, RunTransformRecord, SafetyRecord};

fn id(s: &str) -> Id {
    Id::parse(s).unwrap()
}

fn fill(s: &SqliteStore) {
    let mut records = Vec::new();
    for seq in 0..300u64 {
        let stamp_ns = 1_000_000_000 * seq as i64;
        records.push(Record::Frame(FrameRecord {
            robot_id: id(if seq % 2 == 0 { "robot-1" } else { "robot-2" }),
            run_id: 7,
            seq,
            stamp_ns,
            robot_stamp_ns: stamp_ns - 5,
            received_ns: stamp_ns + 3,
            pose_site: [seq as f64, 1.0, 0.5],
            late: seq % 50 == 0,
            observations: (0..(seq % 3))
                .map(|k| ObservationRecord {
                    track_id: k,
                    site_track_id: Some(k + 1),
                    label: Label::Person,
                    confidence: 0.75,
                    position: [k as f64, 2.0],
                    velocity: [0.1, 0.0],
                    half_width: 0.3,
                    state: MotionState::Moving,
                    covariance: [0.1, 0.01, 0.2],
                    lidar: true,
                    camera: k == 1,
                })
                .collect(),
            backfill: Vec::new(),
        }));
        records.push(Record::SiteTracks(vec![SiteTrack {
            id: 1 + seq % 4,
            stamp_ns,
            first_seen_ns: 0,
            position: Vector2::new(seq as f64 * 0.1, -1.5),
            velocity: Vector2::new(0.2, 0.0),
            covariance: Matrix2::new(0.1, 0.02, 0.02, 0.3),
            label: if seq % 5 == 0 { Label::Unknown } else { Label::Person },
            confidence: 0.5,
            state: MotionState::Stationary,
            half_width: 0.25,
            robots: vec![id("robot-1"), id("robot-2")],
        }]));
    }
    let alert = Alert {
        kind: sitetrack_site::AlertKind::Proximity,
        track_id: 2,
        robot_id: Some(id("robot-1")),
        zone_id: None,
        started_ns: 5_000_000_000,
        ended_ns: Some(9_000_000_000),
        min_distance_m: Some(1.2),
        position: [1.0, 2.0],
        end_reason: None,
    };
    records.push(Record::Alert(alert.clone()));
    records.push(Record::Safety(SafetyRecord {
        robot_id: id("robot-1"),
        run_id: 7,
        seq: 4,
        stamp_ns: 4_000_000_000,
        level: SafetyLevel::Stop,
        reason: SafetyReason::Distance,
        nearest_distance_m: Some(0.4),
        speed_limit_mps: 0.0,
    }));
    records.push(Record::RunTransform(RunTransformRecord {
        robot_id: id("robot-2"),
        run_id: 7,
        site_from_map: [1.0, 2.0, 0.1],
        set_by: "ops".into(),
        set_ns: 10,
    }));
    records.push(Record::Merge(MergeRecord { merged: 4, into: 1, stamp_ns: 200_000_000_000 }));
    s.append(&records).unwrap();
    let ack = AlertAction { kind: ActionKind::Acknowledge, user: "ana".into(), comment: "seen".into(), at_ns: 9_500_000_000 };
    s.put_alert_action(&alert.id(), &ack).unwrap();
    s.put_zone(&ZoneRecord { id: id("pit"), spec: "{\"kind\":\"exclusion\"}".into(), set_by: "ana".into(), set_ns: 3 }).unwrap();
    for (from_ns, until_ns) in [(10, 100), (200, 200)] {
        s.put_mute(&MuteRecord { zone_id: id("pit"), from_ns, until_ns, user: "ana".into(), comment: "lift".into() }).unwrap();
    }
    s.put_token(&TokenRecord {
        id: "0123456789abcdef".into(),
        user: "ana".into(),
        sites: vec!["demo".into()],
        scopes: vec![Scope::Read],
        sha256: "ab".repeat(32),
        created_ns: 1,
        revoked: false,
    })
    .unwrap();
    s.put_plan(&PlanRecord { geojson: "{\"type\":\"FeatureCollection\",\"features\":[]}".into(), set_by: "ana".into(), set_ns: 2 })
        .unwrap();
    let image = PlanImageRecord {
        media_type: "image/png".into(),
        bytes: 4,
        width: 2,
        height: 1,
        points: [[0.0, 0.0, 0.0, 0.0], [2.0, 1.0, 10.0, 5.0]],
        set_by: "ana".into(),
        set_ns: 2,
    };
    s.put_plan_image(&image, &[1, 2, 3, 4]).unwrap();
    s.reserve_site_track_ids(10_000).unwrap();
}

/// Everything a store serves, to compare two stores.
fn everything(s: &dyn Store) -> String {
    let all = HistoryQuery { from_ns: i64::MIN, to_ns: i64::MAX, robot: None, label: None, limit: 100_000, after: None };
    let tracks: Vec<_> = s.history(&all).unwrap().into_iter().map(|r| r.track).collect();
    let frames = [s.frame_seqs(&id("robot-1")).unwrap(), s.frame_seqs(&id("robot-2")).unwrap()];
    format!(
        "{tracks:?}\n{frames:?}\n{:?}\n{:?}\n{:?}\n{:?}\n{:?}\n{:?}\n{:?}\n{:?}\n{:?}\n{:?}\n{:?}\n{:?}",
        s.alerts(&AlertQuery::range(i64::MIN, i64::MAX, 100)).unwrap(),
        s.safety_changes(i64::MIN, i64::MAX, 100).unwrap(),
        s.resume_state().unwrap(),
        s.merges_of(4).unwrap(),
        s.zones().unwrap(),
        s.mutes().unwrap(),
        s.tokens().unwrap(),
        s.plan().unwrap(),
        s.plan_image().unwrap(),
        s.plan_image_data().unwrap(),
        s.robot_fixes(i64::MIN, i64::MAX).unwrap(),
        s.person_updates(i64::MIN, i64::MAX).unwrap(),
    )
}

#[test]
fn a_sqlite_site_is_copied_into_postgres_whole_and_only_once() {
    let dir = tempfile::tempdir().unwrap();
    let source = SqliteStore::open(dir.path()).unwrap();
    fill(&source);
    let store = postgres_store();
    let run = || {
        std::process::Command::new(env!("CARGO_BIN_EXE_site-server"))
            .args(["migrate", "--site", "demo", "--from"])
            .arg(format!("sqlite:{}", dir.path().join("sitetrack.sqlite3").display()))
            .arg("--to")
            .arg(format!("postgres:{}", store.postgres_url))
            .output()
            .unwrap()
    };
    let out = run();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(said.contains("migrated site demo"), "{said}");
    let target = store.open(dir.path(), "demo").unwrap();
    assert_eq!(everything(target.as_ref()), everything(&source), "the same history, read back through the Store trait");
    // Each observation came along with its frame (300 frames, 0-2 observations each).
    let mut c = postgres::Client::connect(&store.postgres_url, postgres::NoTls).unwrap();
    let observations: i64 = c.query_one("SELECT count(*) FROM observations WHERE site = 'demo'", &[]).unwrap().get(0);
    assert_eq!(observations, 300);

    let again = run();
    assert!(!again.status.success(), "a second copy would double the history");
    assert!(String::from_utf8_lossy(&again.stderr).contains("already holds history"), "{}", String::from_utf8_lossy(&again.stderr));
    for (from, to) in [("sqlite:/nonexistent", store.postgres_url.clone()), ("mysql:x", store.postgres_url.clone())] {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_site-server"))
            .args(["migrate", "--site", "demo", "--from", from, "--to"])
            .arg(format!("postgres:{to}"))
            .output()
            .unwrap();
        assert!(!out.status.success() && !out.stderr.is_empty(), "{from}");
    }
}
