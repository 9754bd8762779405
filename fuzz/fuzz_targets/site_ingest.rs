//! Bytes as a stream of TrackFrames (raw payloads, and frames built from the bytes'
//! numbers, absurd values included) from two configured robots and an unknown one, with
//! liveliness changes, ticks and safety states, through the site server's ingest checks,
//! site fusion and proximity alerts as they run (`sitetrack-site`): no panic, and every
//! site track, every stored record, every alert and every safety state kept finite.
#![no_main]

use std::sync::Arc;

use libfuzzer_sys::fuzz_target;
use nalgebra::{Isometry2, Vector2};
use sitetrack_proto::{self as wire, Id};
use sitetrack_site::{
    Accepted, AlertConfig, Ingest, IngestConfig, IngestSetup, LocalTime, Metrics, ProximityMonitor, ResumeState, Shift, SiteFusionConfig,
    SiteTrack, Weekday, Zone, ZoneConfig, ZoneKind, ZoneMonitor,
};

/// Reads numbers off the input; zeros once it is used up.
struct Bytes<'a>(&'a [u8]);

impl Bytes<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0u8; N];
        let n = N.min(self.0.len());
        out[..n].copy_from_slice(&self.0[..n]);
        self.0 = &self.0[n..];
        out
    }
    fn u8(&mut self) -> u8 {
        self.take::<1>()[0]
    }
    fn u16(&mut self) -> u16 {
        u16::from_le_bytes(self.take())
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
    /// Mostly ordinary values (small integers and halves), sometimes any bit pattern.
    fn f64(&mut self) -> f64 {
        match self.u8() % 4 {
            0 => f64::from_le_bytes(self.take()),
            k => f64::from(self.u16() as i16) / (2.0 * f64::from(k)),
        }
    }
    fn slice(&mut self, n: usize) -> &[u8] {
        let n = n.min(self.0.len());
        let (a, b) = self.0.split_at(n);
        self.0 = b;
        a
    }
}

fn id(s: &str) -> Id {
    Id::parse(s).expect("a valid id")
}

fn finite_track(t: &SiteTrack) -> bool {
    t.position.iter().chain(t.velocity.iter()).chain(t.covariance.iter()).all(|v| v.is_finite())
        && t.half_width.is_finite()
        && t.confidence.is_finite()
}

const ROBOTS: [&str; 3] = ["r1", "r2", "stranger"];

fn frame(b: &mut Bytes<'_>, robot: &str, now_ns: i64) -> Vec<u8> {
    let tracks = (0..b.u8() % 6)
        .map(|_| wire::Track {
            track_id: u64::from(b.u8() % 8),
            label: [wire::Label::Person, wire::Label::Unknown, wire::Label::Vehicle, wire::Label::Other][usize::from(b.u8() % 4)],
            label_confidence: f32::from(b.u8()) / 255.0,
            position: [b.f64(), b.f64()],
            velocity: [b.f64(), b.f64()],
            half_width: b.f64().abs(),
            motion_state: if b.u8() % 2 == 0 { wire::MotionState::Moving } else { wire::MotionState::Stationary },
            life: u32::from(b.u8()),
            position_covariance: [b.f64(), b.f64() / 8.0, b.f64()],
            lidar_support: b.u8() % 2 == 0,
            camera_support: b.u8() % 2 == 0,
        })
        .collect();
    let seq = match b.u8() % 4 {
        0 => b.u64(),
        _ => u64::from(b.u16() % 64),
    };
    let stamp_ns = match b.u8() % 4 {
        0 => b.u64() as i64,
        _ => now_ns - i64::from(b.u16()) * 1_000_000,
    };
    wire::TrackFrame {
        site_id: id(if b.u8() % 16 == 0 { "other-site" } else { "site" }),
        robot_id: id(robot),
        seq,
        stamp_ns,
        robot_pose: wire::Pose { position: [b.f64(), b.f64(), 0.5], rotation_xyzw: [0.0, 0.0, 0.0, 1.0] },
        map_frame_id: "map".into(),
        tracks,
        run_id: if b.u8() % 8 == 0 { b.u64() } else { 1 + u64::from(b.u8() % 3) },
    }
    .encode()
}

fn safety(b: &mut Bytes<'_>, robot: &str) -> Vec<u8> {
    let level = [wire::SafetyLevel::Clear, wire::SafetyLevel::Caution, wire::SafetyLevel::Stop][usize::from(b.u8() % 3)];
    wire::SafetyState {
        site_id: id("site"),
        robot_id: id(robot),
        run_id: 1 + u64::from(b.u8() % 3),
        seq: u64::from(b.u16()),
        stamp_ns: b.u64() as i64,
        level,
        reason: wire::SafetyReason::Distance,
        nearest_distance_m: (b.u8() % 2 == 0).then(|| b.f64()),
        nearest_track_id: None,
        nearest_position: [b.f64(), b.f64()],
        time_to_contact_s: (b.u8() % 2 == 0).then(|| b.f64()),
        speed_limit_mps: b.f64(),
        robot_speed_mps: b.f64(),
        persons_in_caution: u32::from(b.u8()),
    }
    .encode()
}

fuzz_target!(|data: &[u8]| {
    let setup = IngestSetup {
        site: id("site"),
        transforms: [(id("r1"), Isometry2::identity()), (id("r2"), Isometry2::new(Vector2::new(10.0, -3.0), 1.0))].into_iter().collect(),
        accept_unknown: false,
        ingest: IngestConfig { clock_window_ms: 2_000, ..IngestConfig::default() },
        fusion: SiteFusionConfig::default(),
        calibration: Default::default(),
    };
    let mut ingest = Ingest::new(&setup, &ResumeState::default(), Arc::new(Metrics::default()));
    let mut alerts = ProximityMonitor::new(AlertConfig::default());
    // An exclusion zone with robot proximity around the site's origin, and one that is
    // never on shift, beside the proximity alerts.
    let mut zones = ZoneMonitor::new(&ZoneConfig::default(), 0.3);
    let square = vec![[-20.0, -20.0], [20.0, -20.0], [20.0, 20.0], [-20.0, 20.0]];
    let never = Shift::parse(vec![Weekday::Sun], "03:00", "03:01").expect("a shift");
    zones.set_zones(
        vec![
            Zone::new(id("pit"), "pit", ZoneKind::Exclusion, square.clone(), 0.5, Some(3.0), vec![]).expect("a zone"),
            Zone::new(id("bay"), "bay", ZoneKind::WorkArea, square, 0.0, Some(2.0), vec![never.clone()]).expect("a zone"),
        ],
        0,
    );
    let mut now_ns: i64 = 1_700_000_000_000_000_000;
    let mut b = Bytes(data);
    for _ in 0..64 {
        if b.0.is_empty() {
            break;
        }
        now_ns = now_ns.saturating_add(i64::from(b.u16()) * 100_000);
        let op = b.u8();
        let robot = ROBOTS[usize::from(op / 8) % ROBOTS.len()];
        let key = format!("sitetrack/site/robot/{robot}/tracks");
        let result = match op % 10 {
            0 => {
                let n = usize::from(b.u16() % 512);
                let raw = b.slice(n).to_vec();
                ingest.frame(&key, &raw, now_ns)
            }
            1 => {
                ingest.liveliness(&format!("sitetrack/site/robot/{robot}"), b.u8() % 2 == 0);
                continue;
            }
            2 => {
                ingest.run_liveliness(&format!("sitetrack/site/robot/{robot}/run/{}", 1 + b.u8() % 3), b.u8() % 2 == 0);
                continue;
            }
            3 => {
                ingest.tick(now_ns);
                continue;
            }
            4 | 5 => {
                // A safety state: raw bytes, or one built from the bytes' numbers.
                let payload = if op % 10 == 4 {
                    let n = usize::from(b.u16() % 256);
                    b.slice(n).to_vec()
                } else {
                    safety(&mut b, robot)
                };
                if let Some(change) = ingest.safety(&format!("sitetrack/site/robot/{robot}/safety"), &payload, now_ns) {
                    assert!(change.speed_limit_mps.is_finite() && change.nearest_distance_m.is_none_or(f64::is_finite), "{change:?}");
                }
                for r in ingest.robots() {
                    if let Some(s) = r.safety {
                        assert!(s.speed_limit_mps.is_finite() && s.robot_speed_mps.is_finite(), "{s:?}");
                    }
                }
                continue;
            }
            _ => {
                let payload = frame(&mut b, robot, now_ns);
                ingest.frame(&key, &payload, now_ns)
            }
        };
        match result {
            Ok(Accepted::Live { record, fusion }) => {
                assert!(fusion.updated.iter().all(finite_track), "fused: {:?}", fusion.updated);
                assert_eq!(fusion.assignment.len(), record.observations.len());
                assert!(record.pose_site.iter().all(|v| v.is_finite()));
                let robots: Vec<(Id, [f64; 2])> =
                    ingest.robots().into_iter().filter_map(|r| r.pose_site.map(|p| (r.robot_id, [p[0], p[1]]))).collect();
                let tracks = ingest.tracks();
                let local = LocalTime { weekday: Weekday::from_monday(usize::from(op % 7)), minute: b.u16() % 1440 };
                let changes = alerts.update(record.stamp_ns, &tracks, &robots).into_iter().chain(zones.update(
                    record.stamp_ns,
                    local,
                    &tracks,
                    &robots,
                ));
                for change in changes {
                    let (sitetrack_site::AlertChange::Started(a) | sitetrack_site::AlertChange::Ended(a)) = change;
                    assert!(a.min_distance_m.is_none_or(f64::is_finite) && a.position.iter().all(|v| v.is_finite()), "{a:?}");
                    let off_shift = !never.covers(local) && a.ended_ns.is_none();
                    assert!(!(off_shift && a.zone_id.as_ref().map(Id::as_str) == Some("bay")), "a zone off shift raised {a:?}");
                }
            }
            Ok(Accepted::Late { record }) => {
                assert!(record.backfill.iter().all(finite_track));
                assert!(
                    record.observations.iter().all(|o| o.position.iter().chain(&o.velocity).chain(&o.covariance).all(|v| v.is_finite()))
                );
            }
            Ok(Accepted::Duplicate) | Err(_) => {}
        }
        assert!(ingest.tracks().iter().all(finite_track), "live: {:?}", ingest.tracks());
    }
});
